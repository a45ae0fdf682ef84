import os
import sys

import numpy as np
import pytest

# SDynPy (the interchange tests' other reader) imports Qt; the tests have no screen.
os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

if os.environ.get("MICROVIB_HIDE_ENGINE") == "1":
    # The suite as a user without the optional extra sees it (``pip install ".[test]"``): importing the
    # engine fails, engine tests skip with their reason, everything else must pass. .ci/run runs this too.
    sys.modules["mujoco"] = None

from microvib.files.model_file import load_model


@pytest.fixture(scope="session")
def paper_model():
    """The built-in default: the paper's simulator."""
    return load_model().simulator


@pytest.fixture(scope="session")
def eccentric_model(paper_model):
    """Not the paper's: payload off the axis, other geometry, damping, mount offset."""
    from microvib.files.model_file import simulator_from_dict
    values = {
        "geometry": {"platform_radius": 0.11, "base_radius": 0.2, "height": 0.25, "platform_angle": 24.0,
                     "base_angle": 80.0, "mount_offset": 0.03},
        "platform": {"mass": 6.2, "com": [0.021, -0.013, 0.045],
                     "inertia": [[0.041, 0.002, -0.001], [0.002, 0.037, 0.0015], [-0.001, 0.0015, 0.066]]},
        "legs": {"upper_mass": 0.5, "upper_com": 0.07, "upper_inertia": 7e-4, "lower_mass": 1.6,
                 "lower_com": 0.09, "lower_inertia": 2.0e-3, "stiffness": 2.2e4, "damping": 12.0},
    }
    return simulator_from_dict(values)


@pytest.fixture(params=["paper", "eccentric"])
def any_model(request, paper_model, eccentric_model):
    return paper_model if request.param == "paper" else eccentric_model


def smooth_trajectory(seed, amplitude=(3e-3, 3e-3, 3e-3, 8e-3, 8e-3, 8e-3)):
    """A random sum-of-sines pose trajectory and its exact derivatives: q(t), dq/dt, d2q/dt2."""
    rng = np.random.default_rng(seed)
    amp = rng.uniform(0.3, 1.0, size=(3, 6)) * np.asarray(amplitude)
    freq = rng.uniform(2.0, 60.0, size=(3, 6))
    phase = rng.uniform(0, 2 * np.pi, size=(3, 6))

    def traj(t):
        t = np.atleast_1d(t)[:, None, None]
        arg = 2 * np.pi * freq * t + phase
        w = 2 * np.pi * freq
        q = (amp * np.sin(arg)).sum(axis=1)
        qd = (amp * w * np.cos(arg)).sum(axis=1)
        qdd = (-amp * w**2 * np.sin(arg)).sum(axis=1)
        return q, qd, qdd
    return traj
