"""Slow per-sample reference implementation of the inverse dynamics and base wrench.

Written as plain loops over samples and legs with 3-vectors, the way a
MATLAB transliteration would, to check the vectorised path against. Not
used by the package.
"""

import math

import numpy as np


def rot(g, b, a):
    Rx = np.array([[1, 0, 0], [0, math.cos(g), -math.sin(g)], [0, math.sin(g), math.cos(g)]])
    Ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    Rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def reference_inverse_dynamics(model, pose, twist, twist_rate):
    """Leg forces (n, 6) and base wrench (n, 6), one sample and one leg at a time."""
    n_samples = len(pose)
    forces = np.zeros((n_samples, 6))
    wrench = np.zeros((n_samples, 6))
    L0 = [float(np.linalg.norm(model.platform_origin + model.platform_joints[i] - model.base_joints[i]))
          for i in range(6)]
    Ileg = model.upper_inertia + model.lower_inertia
    for s in range(n_samples):
        x = pose[s]
        R = rot(x[3], x[4], x[5])
        t = model.platform_origin + x[:3]
        v, w = twist[s][:3], twist[s][3:]
        dv, dw = twist_rate[s][:3], twist_rate[s][3:]
        A = np.zeros((6, 6))
        rhs = np.zeros(6)
        legs = []
        for i in range(6):
            r = R @ model.platform_joints[i]
            p = t + r
            b = model.base_joints[i]
            lvec = p - b
            L = float(np.sqrt(lvec @ lvec))
            u = lvec / L
            vp = v + np.cross(w, r)
            ap = dv + np.cross(dw, r) + np.cross(w, np.cross(w, r))
            Ld = float(u @ vp)
            # axis rate and the time derivative of om by the quotient rule
            ud = (vp - Ld * u) / L
            Ldd = float(ud @ vp + u @ ap)
            ad_perp = (ap - Ldd * u - Ld * ud) / L - (vp - Ld * u) * Ld / L**2   # d/dt of ud
            eps = np.cross(u, ad_perp)     # om = u x ud, so eps = u x udd (ud x ud = 0)
            acu = ap - model.upper_com * ad_perp
            acl = model.lower_com * ad_perp
            dH = (model.upper_mass * (L - model.upper_com) * np.cross(u, acu)
                  + model.lower_mass * model.lower_com * np.cross(u, acl) + Ileg * eps)
            a1 = model.ujoint_axes[i]
            a2 = np.cross(u, a1)
            a2 = a2 / np.linalg.norm(a2)
            h = np.cross(a1, a2)
            Mu = float(u @ dH) / float(u @ h)
            D = np.cross(dH - Mu * h, u) / L
            S = model.upper_mass * float(u @ acu) + model.stiffness * (L - L0[i]) + model.damping * Ld
            known = D + S * u
            rhs[:3] += known
            rhs[3:] += np.cross(r, known)
            A[:3, i] = u
            A[3:, i] = np.cross(r, u)
            legs.append((b, u, acu, acl, known, Mu, h))
        rc = R @ model.platform_com
        ac = dv + np.cross(dw, rc) + np.cross(w, np.cross(w, rc))
        Ib = R @ model.platform_inertia @ R.T
        rhs[:3] += model.platform_mass * ac
        rhs[3:] += Ib @ dw + np.cross(w, Ib @ w) + np.cross(rc, model.platform_mass * ac)
        f = np.linalg.solve(A, rhs)
        forces[s] = f
        O = np.array([0.0, 0.0, -model.mount_offset])
        for i, (b, u, acu, acl, known, Mu, h) in enumerate(legs):
            g = known - f[i] * u
            fu = model.upper_mass * acu + model.lower_mass * acl - g
            wrench[s, :3] -= fu
            wrench[s, 3:] -= np.cross(b - O, fu) + Mu * h
    return forces, wrench
