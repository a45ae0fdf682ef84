import numpy as np
from typer.testing import CliRunner

from microvib.files.model_file import default_model_text


def model_with(tmp_path, legs_line):
    """The default model file with one more line in [legs]."""
    text = default_model_text().replace("[legs]\n", "[legs]\n" + legs_line + "\n")
    path = tmp_path / "model.toml"
    path.write_text(text)
    return path


# Large motion: millimetres and tens of milliradians, far beyond micro-vibration.
LARGE = (4e-3, 4e-3, 4e-3, 3e-2, 3e-2, 3e-2)

#: Eighth-order central difference weights on nine points, for d/dt at the middle one.
STENCIL = np.array([1 / 280, -4 / 105, 1 / 5, -4 / 5, 0, 4 / 5, -1 / 5, 4 / 105, -1 / 280])


def motion(seed, t, amplitude=LARGE):
    """A smooth random pose trajectory at times ``t``: pose, twist, twist rate (from conftest.smooth_trajectory)."""
    from conftest import smooth_trajectory

    from microvib import kinematics as kin
    q, qd, qdd = smooth_trajectory(seed, amplitude)(t)
    tw, twr = kin.twist_from_pose_rates(q, qd, qdd)
    return q, tw, twr


def time_derivative(f, t, h):
    """``d/dt f(t)`` by :data:`STENCIL` with step ``h``; ``f`` takes an array of times."""
    return sum(c * f(t + (k - 4) * h) for k, c in enumerate(STENCIL)) / h


def run(args):
    """The command line on ``args`` (paths and numbers as strings), in-process."""
    from microvib.cli import app
    return CliRunner().invoke(app, [str(a) for a in args])


def one_line_error(result, *fragments):
    """Exit status 2, exactly one line ``error: ...`` and no traceback; each fragment in that line."""
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.splitlines() if line.startswith("error: ")]
    assert len(lines) == 1 and "Traceback" not in result.output, result.output
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


def relative_rms_difference(a, b):
    """Each channel's RMS difference (6,) over the largest RMS of its kind (forces, moments) in ``b``: how the
    fast paths are held against the nonlinear rig."""
    rms = np.sqrt(np.mean(b**2, axis=0))
    ref = np.r_[[rms[:3].max()] * 3, [rms[3:].max()] * 3]
    return np.sqrt(np.mean((a - b) ** 2, axis=0)) / ref
