"""The wheel fit on wheels that obey physics it did not write, and a held-out speed reproduced by a campaign.

Measured by hand (the engine's records take a few minutes a wheel). The truths:

* ``s2e``: the sample reaction wheel of the S2E simulator (University of Tokyo ISSL, ``ut-issl/s2e-core``,
  "harmonic coefficients from experiments": twelve harmonics each on the radial force and the radial torque,
  as published; shipped as ``microvib/data/s2e_sample_wheel.toml``), with an axial set and a motor's torque ripple of our choice, on a rigid rotor on a flexible
  mount integrated in MuJoCo (:mod:`microvib.machine.wheel_engine`): its whirls, its transmissibility and its
  floor come out of the integration; nothing of the fit's is used to make it.
* ``engine-3801``, ``engine-3802``: two wheels drawn at random from those seeds (used for nothing before), on
  rotors drawn as well, integrated the same way.
* ``mount``: the S2E table on a non-spinning mount's modes, each passing the transmissibility of a mass on a
  spring and damper at its own frequency, both whirls on the radial force and the rocking moment, the axial
  mode on the axial force, written here from that formula (the form of the trial that filed the issue).
* ``coupled``: the S2E wheel on a rotor whose mount's elastic centre is 15 mm off its centre of mass: the
  force and the moment pass into each other, which the fit's modal form holds only approximately.
* ``demonstration``: the shipped demonstration wheel (what ``microvib wheel record`` synthesises) on the rotor
  its file describes, integrated in the engine, at 600-3000 rpm (its top speed): tones of tenths of newtons,
  which a simulator can play above its noise.

Each is measured at 20 steady speeds from 600 to 6300 rpm, 10 s each at 5 kHz, with Mz, the wheel's centre 5 cm
above the table's origin, its floor white at its source and 40 dB (in a 1 Hz band) under each channel's largest
tone at the top speed (the demonstration wheel: its file's floor); and fitted (``fit_wheel``, what ``microvib
wheel fit`` runs). With ``--held-out`` the demonstration wheel is also recorded for 60 s at 1950 rpm, a speed its
ladder does not hold, and a campaign on a machine drawn from the example tolerances reproduces the fitted wheel
there (the S2E wheel's tones, milli- to micronewtons, are under the example rig's noise). Usage::

    python docs/by-hand/wheel_fit.py OUT [--held-out] [NAME ...]
"""

from __future__ import annotations

import json
import sys
import tempfile
import time as clock
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from importlib import resources
from pathlib import Path

import numpy as np

from microvib.disturbance.wheel import CHANNEL_AXES, Harmonics, wheel_tone_table
from microvib.disturbance.wheel_fit import fit_wheel
from microvib.disturbance.wheel_modes import branch_gain
from microvib.disturbance.wheel_rotor import RotorOnMount, RotorWheel
from microvib.files.wheel_file import load_wheel
from microvib.files.wheel_records import WheelRecord

NAMES = ["s2e", "engine-3801", "engine-3802", "mount", "coupled", "demonstration"]
SPEEDS = np.linspace(600.0, 6300.0, 20)
#: The demonstration wheel runs to 3000 rpm; its held-out speed is between two of its ladder's.
DEMO_SPEEDS = np.linspace(600.0, 3000.0, 20)
HELD_OUT_RPM, HELD_OUT_S = 1950.0, 60.0
RATE, DURATION, CENTRE = 5000.0, 10.0, np.array([0.0, 0.0, 0.05])
TOP = SPEEDS[-1] * np.pi / 30

#: An axial set and a motor's ripple of our choice, beside the published table.
AXIAL = [(1.0, 4e-8), (2.0, 2e-8), (2.9, 1.6e-8), (3.88, 8e-9), (4.48, 1.2e-8), (5.33, 8e-9), (6.44, 6e-9),
         (8.12, 4e-9), (9.41, 4e-9), (10.9, 3.2e-9)]
RIPPLE = [(6.0, 2e-10), (12.0, 1e-10)]
S2E_ROTOR = dict(mass=0.6, transverse_inertia=3.0e-4, polar_inertia=4.5e-4, radial_hz=420.0, radial_damping=0.015,
                 axial_hz=260.0, axial_damping=0.02, rocking_hz=170.0, rocking_damping=0.012)
#: The ``mount`` wheel's modes: (kind, f0 [Hz], damping, shares, gyroscopic ratio).
MOUNT_MODES = [("forward_whirl", 170.0, 0.015, {"radial_force": 0.4, "rocking_moment": 1.0}, 1.5),
               ("backward_whirl", 170.0, 0.02, {"radial_force": 0.3, "rocking_moment": 0.8}, 1.5),
               ("axial", 260.0, 0.02, {"axial_force": 1.0}, 0.0)]


def _harmonics(table, rng):
    return Harmonics(np.array([h for h, _ in table], float), np.array([c for _, c in table], float),
                     rng.uniform(0, 2 * np.pi, len(table)))


def _floor(sources):
    """Each channel's white source ASD: 40 dB under its largest tone at the top speed, in a 1 Hz band."""
    return {c: float(np.sqrt(1e-4 * (np.max(hm.coefficients) * TOP**2) ** 2 / 2)) for c, hm in sources.items()}


def s2e_sources(rng):
    """The published table (the shipped ``s2e_sample_wheel.toml``, its phases from its seed) and our axial set
    and ripple (phases from ``rng``)."""
    s2e = load_wheel(resources.files("microvib.data") / "s2e_sample_wheel.toml", np.zeros(3))
    tables = (("axial_force", AXIAL), ("axial_moment", RIPPLE))
    return {"radial_force": s2e.channels["radial_force"], "rocking_moment": s2e.channels["rocking_moment"],
            **{c: _harmonics(t, rng) for c, t in tables}}


def drawn_wheel(seed):
    """A wheel and a rotor drawn at random: each channel a fundamental and 7-11 more harmonics (non-integer at
    1.3-15), a fifth to a hundredth of it; a motor's ripple at two of orders 6-24; the rotor's modes at rest:
    rocking 60-250 Hz (gyroscopic ratio 0.8-1.8), radial 200-600 Hz, axial 120-450 Hz, damping 0.008-0.04."""
    rng = np.random.default_rng(seed)
    mass = rng.uniform(0.5, 6.0)
    it, a = mass * rng.uniform(2e-4, 2e-3), rng.uniform(0.8, 1.8)
    rotor = RotorOnMount.from_modes(mass=mass, transverse_inertia=it, polar_inertia=a * it,
                                    radial_hz=rng.uniform(200, 600), radial_damping=rng.uniform(0.008, 0.04),
                                    axial_hz=rng.uniform(120, 450), axial_damping=rng.uniform(0.008, 0.04),
                                    rocking_hz=rng.uniform(60, 250), rocking_damping=rng.uniform(0.008, 0.04))
    fundamentals = {"radial_force": 10 ** rng.uniform(-7, -5)}
    fundamentals["axial_force"] = fundamentals["radial_force"] * 10 ** rng.uniform(-1.3, -0.3)
    fundamentals["rocking_moment"] = fundamentals["radial_force"] * 10 ** rng.uniform(-2, -1)
    sources = {}
    for name, fund in fundamentals.items():
        orders = [1.0] if name != "axial_force" else [1.0, 2.0]
        while len(orders) < rng.integers(8, 13):
            h = round(float(rng.uniform(1.3, 15.0)), 3)
            if all(abs(h - x) > 0.08 for x in orders):
                orders.append(h)
        coef = np.concatenate([[fund], fund * np.exp(rng.uniform(np.log(1 / 100), np.log(1 / 5), len(orders) - 1))])
        sources[name] = Harmonics(np.array(orders), coef, rng.uniform(0, 2 * np.pi, len(orders)))
    ripple = fundamentals["rocking_moment"] * 10 ** rng.uniform(-1.5, -0.5)
    sources["axial_moment"] = Harmonics(np.array(sorted(rng.choice([6.0, 8.0, 12.0, 16.0, 24.0], 2, replace=False))),
                                        ripple * np.array([1.0, 0.5]), rng.uniform(0, 2 * np.pi, 2))
    return RotorWheel(rotor, sources, _floor(sources), CENTRE)


def demonstration_wheel():
    """The shipped demonstration wheel on the rotor its file's comment gives (its modes are that rotor's)."""
    from microvib.files.wheel_file import demonstration_wheel_path

    model = load_wheel(demonstration_wheel_path(), np.zeros(3))
    rotor = RotorOnMount.from_modes(mass=4.0, transverse_inertia=0.04, polar_inertia=0.048, radial_hz=300.0,
                                    radial_damping=0.02, axial_hz=150.0, axial_damping=0.03, rocking_hz=80.0,
                                    rocking_damping=0.02)
    return RotorWheel(rotor, dict(model.channels), {c: float(v[0]) for c, v in model.floor.asd.items()}, CENTRE)


def engine_wheel(name):
    if name.startswith("engine-"):
        return drawn_wheel(int(name.split("-")[1]))
    if name == "demonstration":
        return demonstration_wheel()
    rng = np.random.default_rng(9000)
    sources = s2e_sources(rng)
    rotor = RotorOnMount.from_modes(**S2E_ROTOR, elastic_centre=0.015 if name == "coupled" else 0.0)
    return RotorWheel(rotor, sources, _floor(sources), CENTRE)


def _engine_record(args):
    from microvib.machine.wheel_engine import record_engine_wheel

    name, k, rpm, duration = args
    rec = record_engine_wheel(engine_wheel(name), speed_rpm=rpm, duration=duration, rate=RATE,
                              rng=np.random.default_rng([sum(name.encode()), k]))
    if name == "demonstration":
        rec.wrench[:, 5] = np.nan                   # its file has no axial moment: a five-channel table
    return WheelRecord(f"{rpm:.0f} rpm", rec.time, rec.wrench, rec.speed, rec.angle - rec.angle[0], True)


def _mount_gain(channel, f, nu):
    """The ``mount`` wheel's transmissibility, written from the mass-on-spring formula (not the package's)."""
    out = np.ones_like(np.asarray(f, float), dtype=complex)
    for kind, f0, zeta, shares, a in MOUNT_MODES:
        if channel in shares:
            split = a * nu
            fm = (0.5 * (np.sqrt(split**2 + 4 * f0**2) + split) if kind == "forward_whirl" else
                  0.5 * (np.sqrt(split**2 + 4 * f0**2) - split) if kind == "backward_whirl" else f0)
            r = f / fm
            out = out + shares[channel] * r**2 / (1 - r**2 + 2j * zeta * r)
    return out


def mount_records(speeds, duration=DURATION, seed=2):
    rng = np.random.default_rng(seed)
    sources = s2e_sources(np.random.default_rng(9000))
    floor = _floor(sources)
    n = int(RATE * duration)
    t = np.arange(n) / RATE
    out = []
    for rpm in speeds:
        omega = rpm * np.pi / 30
        nu, theta0 = omega / (2 * np.pi), rng.uniform(0, 2 * np.pi)
        local = np.zeros((n, 6))
        for channel, hm in sources.items():
            for h, c, p in zip(hm.orders, hm.coefficients, hm.phases):
                g = _mount_gain(channel, h * nu, nu)
                arg = h * (omega * t + theta0) + p + np.angle(g)
                amp = c * omega**2 * abs(g)
                if channel in ("radial_force", "rocking_moment"):
                    a, b = CHANNEL_AXES[channel]
                    local[:, a] += amp * np.cos(arg)
                    local[:, b] += amp * np.sin(arg)
                else:
                    local[:, CHANNEL_AXES[channel][0]] += amp * np.sin(arg)
        f = np.fft.rfftfreq(n, 1 / RATE)
        for channel, axes in CHANNEL_AXES.items():
            for axis in axes:
                spectrum = np.fft.rfft(rng.standard_normal(n)) * floor[channel] * np.sqrt(RATE / 2)
                local[:, axis] += np.fft.irfft(spectrum * np.abs(_mount_gain(channel, f, nu)), n)
        wrench = local.copy()
        wrench[:, 3:] += np.cross(CENTRE, local[:, :3])
        out.append(WheelRecord(f"{rpm:.0f} rpm", t, wrench, np.full(n, omega), omega * t, True))
    return out


def speeds_of(name):
    return DEMO_SPEEDS if name == "demonstration" else SPEEDS


def records(name, speeds=None, duration=DURATION):
    speeds = speeds_of(name) if speeds is None else speeds
    if name == "mount":
        return mount_records(speeds, duration)
    with ProcessPoolExecutor(2) as pool:
        return list(pool.map(_engine_record, [(name, k, float(rpm), duration) for k, rpm in enumerate(speeds)]))


def truth(name):
    """``(sources, tone gain (channel, f, nu) -> |T|, forward floor PSD (channel, f, nu), modes as rows)``."""
    if name == "mount":
        sources = s2e_sources(np.random.default_rng(9000))
        floor = _floor(sources)
        return (sources, lambda c, f, nu: np.abs(_mount_gain(c, f, nu)),
                lambda c, f, nu: floor[c] ** 2 * np.abs(_mount_gain(c, f, nu)) ** 2,
                [(k, f0, z, g, a, "mount") for k, f0, z, g, a in MOUNT_MODES])
    wheel = engine_wheel(name)
    if wheel.rotor.elastic_centre:
        def t_of(c, f, nu):
            """The coupled rotor's own channel's diagonal transmissibility (what it passes of its own source)."""
            f = np.atleast_1d(np.asarray(f, float))
            if c in ("radial_force", "rocking_moment"):
                k = 0 if c == "radial_force" else 1
                return np.abs(wheel.rotor.transmissibility(f, nu)[..., k, k])
            return np.abs(wheel.rotor.axial_transmissibility(f)) if c == "axial_force" else np.ones_like(f)

        decoupled = replace(wheel.rotor, elastic_centre=0.0).wheel_modes()
        return (wheel.sources, t_of, lambda c, f, nu: wheel.floor_asd[c] ** 2 * t_of(c, f, nu) ** 2,
                [(m.kind, m.frequency, m.damping, m.gains, m.gyroscopic, "rotor (coupled: approximate)")
                 for m in decoupled])
    model = wheel.wheel_model()
    return (wheel.sources, lambda c, f, nu: np.abs(branch_gain(model.modes, c, f, nu, "+")),
            lambda c, f, nu: wheel.floor_asd[c] ** 2 * np.abs(branch_gain(model.modes, c, f, nu, "+")) ** 2,
            [(m.kind, m.frequency, m.damping, m.gains, m.gyroscopic, m.transmission) for m in model.modes])


def compare(name, fit):
    sources, tone, floor, true_modes = truth(name)
    nu = fit.speeds_hz
    w2 = (2 * np.pi * nu) ** 2
    rows, false = [], []
    for c, hm in sources.items():
        for h, coef in zip(hm.orders, hm.coefficients):
            f = h * nu
            inside = (f >= fit.band[0]) & (f <= fit.band[1])
            sigma = np.sqrt(floor(c, f, nu) / DURATION) / np.sqrt(len(CHANNEL_AXES[c]))
            sigma = np.where(sigma > 0, sigma, np.inf)
            per = np.where(inside, coef * w2 * tone(c, f, nu) / sigma, 0.0)
            snr = float(np.sqrt(np.sum(per**2)))
            got = [x for x in fit.harmonics if abs(x.order - h) < 0.005 and c in x.coefficient]
            g = got[0] if got else None
            rows.append(dict(channel=c, order=float(h), C=float(coef), snr=snr, best_segment_snr=float(per.max()),
                             found=None if g is None else g.order,
                             error_pct=None if g is None else 100 * (g.coefficient[c] / coef - 1),
                             sigma_pct=None if g is None else 100 * g.coefficient_sigma[c] / coef,
                             tolerance_pct=100 * max(0.02, 3 / max(snr, 1e-9))))
    held = {(c, float(h)) for c, hm in sources.items() for h in hm.orders}
    for x in fit.harmonics:
        for c in x.coefficient:
            if not any(cc == c and abs(hh - x.order) < 0.005 for cc, hh in held):
                false.append((c, round(x.order, 4), round(x.snr[c], 1)))
    modes = []
    for kind, f0, zeta, gains, a, transmission in true_modes:
        same = [(m, s) for m, s in zip(fit.modes, fit.mode_fit.sigma) if m.kind == kind]
        if not same:
            modes.append(dict(kind=kind, true=(f0, zeta, a, gains, transmission), fitted=None))
            continue
        m, s = min(same, key=lambda ms: abs(np.log(ms[0].frequency / f0)))
        modes.append(dict(kind=kind, true=(f0, zeta, a, gains, transmission),
                          fitted=(m.frequency, m.damping, m.gyroscopic, m.gains, m.transmission),
                          sigma=(s["frequency"], s["damping"], s["gyroscopic"]),
                          f_err_pct=100 * (m.frequency / f0 - 1), zeta_err_pct=100 * (m.damping / zeta - 1),
                          a_err_pct=100 * (m.gyroscopic / a - 1) if a else 0.0))
    band = {c: dict(zip(("measured", "model"), (v.tolist() for v in fit.band_rms(c)))) for c in fit.channels}
    return dict(rows=rows, false=false, modes=modes, band_rms=band,
                extra_modes=[m.kind for m in fit.modes][len(true_modes):])


def render(name, result, seconds):
    rows = result["rows"]
    detectable = [r for r in rows if r["snr"] >= 10]
    found = [r for r in detectable if r["found"] is not None]
    ok = [r for r in found if abs(r["error_pct"]) <= r["tolerance_pct"]]
    hidden = [r for r in found if r["best_segment_snr"] < 5]
    lines = [f"### {name}\n", f"fit {seconds:.1f} s; {len(found)} of the {len(detectable)} harmonic-channel entries with "
             f"a ladder SNR of 10 or more found ({len(hidden)} of them under an SNR of 5 in every single record), "
             f"{sum(r['found'] is not None for r in rows)} of all {len(rows)}; C within max(2 %, 3/SNR) on "
             f"{len(ok)} of {len(found)}; false: {result['false'] or 'none'}\n",
             "| channel | true h | found h | true C | ladder SNR | best record's SNR | C error % | sigma % |",
             "|---|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: (r["channel"], -r["snr"])):
        found = "-" if r["found"] is None else f"{r['found']:.4f}"
        error = "-" if r["error_pct"] is None else f"{r['error_pct']:+.2f}"
        sigma = "-" if r["sigma_pct"] is None else f"{r['sigma_pct']:.2f}"
        lines.append(f"| {r['channel']} | {r['order']:g} | {found} | {r['C']:.3g} | {r['snr']:.1f} | "
                     f"{r['best_segment_snr']:.1f} | {error} | {sigma} |")
    lines += ["", "| mode | true f0 [Hz], zeta, a, shares | fitted | f0 error % | a error % | zeta error % (sigmas) |",
              "|---|---|---|---|---|---|"]
    for m in result["modes"]:
        f0, zeta, a, gains, tr = m["true"]
        true = f"{f0:.2f}, {zeta:.4f}, {a:.3f}, {_shares(gains)} ({tr})"
        if m["fitted"] is None:
            lines.append(f"| {m['kind']} | {true} | not found | | | |")
            continue
        ff, fz, fa, fg, ftr = m["fitted"]
        sd = m["sigma"]
        lines.append(f"| {m['kind']} | {true} | {ff:.2f}, {fz:.4f}, {fa:.3f}, {_shares(fg)} ({ftr}) | "
                     f"{m['f_err_pct']:+.3f} | {m['a_err_pct']:+.2f} | {m['zeta_err_pct']:+.1f} "
                     f"({(fz - zeta) / max(sd[1], 1e-300):+.1f}) |")
    if result["extra_modes"]:
        lines.append(f"\nmodes the wheel does not have: {result['extra_modes']}")
    lines += ["", "band RMS, model against measured, % at each speed:", ""]
    speeds = speeds_of(name)
    lines.append("| channel | " + " | ".join(f"{s:.0f}" for s in speeds) + " |")
    lines.append("|---|" + "---|" * speeds.size)
    for c, v in result["band_rms"].items():
        err = 100 * (np.array(v["model"]) / np.array(v["measured"]) - 1)
        lines.append(f"| {c} | " + " | ".join(f"{e:+.1f}" for e in err) + " |")
    return "\n".join(lines) + "\n"


def _shares(gains):
    return "{" + ", ".join(f"{c.split('_')[0]} {g:.3g}" for c, g in gains.items()) + "}"


def held_out(fit, out: Path):
    """The demonstration wheel at HELD_OUT_RPM: the fitted model's tones, and a campaign's on a drawn machine,
    against the wheel's own 60 s engine record there (amplitudes; the record's start angle is unknown)."""
    from microvib import ClosedLoop, LoopSettings, RigPlayer, load_model, load_rig
    from microvib.disturbance.wheel_check import check_model, check_simulator
    from microvib.files import declared_chain, draw_rig_text, model_rig

    with ProcessPoolExecutor(1) as pool:
        record = pool.submit(_engine_record, ("demonstration", 99, HELD_OUT_RPM, HELD_OUT_S)).result()
    design = load_model()
    model = fit.model(speed_rpm=HELD_OUT_RPM, position=(0.0, 0.0, 0.2478), mount_point=design.simulator.mount_point)
    path = Path(tempfile.mkdtemp()) / "rig.toml"
    path.write_text(draw_rig_text(design, resources.files("microvib.data") / "example_tolerances.toml", seed=907))
    built = load_rig(path)
    told = model_rig(design, dict(declared_chain(built.model.values["measurement"])))
    result = ClosedLoop(told, RigPlayer(built.rig), wheel_tone_table(model),
                        LoopSettings(sample_rate=10_000.0, iterations=4)).run()
    best = result.best
    text = [f"### held out: {HELD_OUT_RPM:.0f} rpm\n", f"a {HELD_OUT_S:g} s engine record there; campaign on the machine "
            f"drawn with seed 907 from the example tolerances at 10 kHz: {len(result.plays)} plays, stopped: "
            f"{result.stopped}\n"]
    summary = {}
    for label, check in (("fitted model", check_model(record, model, spin_axis=(0, 0, 1), centre=CENTRE)),
                         ("campaign", check_simulator(record, model, best.time, best.measured, spin_axis=(0, 0, 1),
                                                      centre=CENTRE, window=best.comparison.window))):
        rows = check.rows(10.0)
        within = [r for r in rows if abs(r[5]) <= 100 * max(0.02, 3 * r[3] / r[2])]
        known = [r for r in rows if r[3] / r[2] < 1 / 300]
        summary[label] = dict(tones=len(rows), within=len(within), worst=max(abs(r[5]) for r in rows),
                              known=len(known), worst_known=max((abs(r[5]) for r in known), default=None))
        text.append(f"{label}: {len(within)} of {len(rows)} tone-axes (10 of the record's standard errors out) within "
                    f"max(2 %, 3 sigma) of the record; largest |error| {summary[label]['worst']:.2f} %; over the "
                    f"{len(known)} the record knows to 1/300, largest {summary[label]['worst_known'] or 0:.2f} %\n")
        text += ["| f [Hz] | axis | error % | record's sigma % |", "|---|---|---|---|"]
        text += [f"| {f:.4g} | {'Fx Fy Fz Mx My Mz'.split()[c]} | {e:+.2f} | {100 * s / a:.2f} |"
                 for f, c, a, s, o, e in rows]
        text.append("")
    (out / "held_out.json").write_text(json.dumps(summary, indent=1))
    return "\n".join(text)


def main(out: Path, with_held_out: bool, names):
    out.mkdir(parents=True, exist_ok=True)
    texts = []
    for name in names:
        started = clock.perf_counter()
        recs = records(name)
        made = clock.perf_counter() - started
        started = clock.perf_counter()
        fit = fit_wheel(recs, axis=(0, 0, 1), centre=CENTRE)
        seconds = clock.perf_counter() - started
        result = compare(name, fit)
        (out / f"{name}.json").write_text(json.dumps(dict(result, fit_seconds=seconds, records_seconds=made),
                                                     indent=1, default=float))
        texts.append(render(name, result, seconds))
        if with_held_out and name == "demonstration":
            texts.append(held_out(fit, out))
        (out / "wheel_fit.md").write_text("\n".join(texts))
        print(texts[-1], flush=True)


if __name__ == "__main__":
    args = sys.argv[1:]
    flag = "--held-out" in args
    rest = [a for a in args[1:] if a != "--held-out"]
    main(Path(args[0]), flag, rest or NAMES)
