"""Random target files: ASD breakpoints (CSV) and full spectral matrices (``.npz``).

**CSV**, a shaker specification's table: a header ``frequency_hz,Fx_asd,Fy_asd,Fz_asd,Mx_asd,My_asd,Mz_asd``
[Hz, N^2/Hz, (N m)^2/Hz] (axes without content may be left out), then one row per breakpoint; optional
columns ``coherence_A_B`` (the ordinary coherence gamma^2 of axes A and B, in [0, 1]) and ``phase_A_B_deg``
(the phase by which A leads B) for axes A before B in ``Fx..Mz``. The ASDs are joined by straight lines on
log-log axes, coherences and phases linearly in log frequency
(:func:`~microvib.disturbance.spectral_target.from_breakpoints`), onto lines ``resolution`` apart.

**NPZ**, as Sandia's Rattlesnake reads a specification: arrays ``f`` (m,) [Hz] at uniformly spaced lines and
``cpsd`` (m, 6, 6) complex, ``E[X X^H]`` per hertz, one-sided.

Every error names the file, and the line and column or the frequency and axes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..disturbance.spectral_target import CHANNELS, SpectralTarget, from_breakpoints
from ..errors import InputFileError, MicrovibError
from .output import atomic_output
from .textfile import read_rows

ASD_COLUMNS = tuple(f"{c}_asd" for c in CHANNELS)
#: The default line spacing of a breakpoint table's target [Hz].
DEFAULT_RESOLUTION = 1.0


def is_spectral_header(names) -> bool:
    """Whether a CSV header is a random target's (a ``frequency_hz`` column and ``*_asd`` columns)."""
    names = {n.strip() for n in names}
    return "frequency_hz" in names and bool(names & set(ASD_COLUMNS))


def _pair_columns():
    for i in range(6):
        for j in range(i + 1, 6):
            yield (i, j), f"coherence_{CHANNELS[i]}_{CHANNELS[j]}", f"phase_{CHANNELS[i]}_{CHANNELS[j]}_deg"


def read_spectral_target(path, resolution: float = DEFAULT_RESOLUTION) -> SpectralTarget:
    """A random target from a CSV of breakpoints or an ``.npz`` matrix (the module docstring)."""
    path = Path(path)
    if path.suffix.lower() == ".npz":
        return _read_npz(path)
    optional = ASD_COLUMNS + tuple(c for _, a, b in _pair_columns() for c in (a, b))
    header, data, lines = read_rows(path, ("frequency_hz",), optional)
    columns = {name: data[:, k] for k, name in enumerate(header)}
    if not any(c in columns for c in ASD_COLUMNS):
        raise InputFileError(str(path), "no ASD column: a random target needs at least one of " + ", ".join(ASD_COLUMNS),
                             line=int(lines[0]) - 1)
    f = columns["frequency_hz"]
    for k in range(1, f.size):
        if not f[k] > f[k - 1]:
            raise InputFileError(str(path), f"the breakpoints must increase ({f[k]:g} Hz after {f[k - 1]:g} Hz)",
                                 line=int(lines[k]), column="frequency_hz")
    if f[0] <= 0:
        raise InputFileError(str(path), f"a breakpoint must be above 0 Hz, got {f[0]:g}", line=int(lines[0]),
                             column="frequency_hz")
    asd = np.zeros((f.size, 6))
    for i, name in enumerate(ASD_COLUMNS):
        if name not in columns:
            continue
        v = columns[name]
        bad = v < 0 if np.all(v == 0) else v <= 0
        if np.any(bad):
            k = int(np.argmax(bad))
            raise InputFileError(str(path), f"an ASD must be positive at every breakpoint (log-log), or zero at all; "
                                 f"got {v[k]:g}", line=int(lines[k]), column=name)
        asd[:, i] = v
    coherence, phase = {}, {}
    for pair, c_name, p_name in _pair_columns():
        if c_name in columns:
            v = columns[c_name]
            bad = (v < 0) | (v > 1)
            if np.any(bad):
                k = int(np.argmax(bad))
                raise InputFileError(str(path), f"a coherence (gamma^2) must lie in [0, 1], got {v[k]:g}",
                                     line=int(lines[k]), column=c_name)
            coherence[pair] = v
        if p_name in columns:
            phase[pair] = columns[p_name]
    try:
        return from_breakpoints(f, asd, resolution=resolution, coherence=coherence, phase_deg=phase)
    except MicrovibError as exc:
        raise InputFileError(str(path), str(exc)) from None


def _read_npz(path: Path) -> SpectralTarget:
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in ("f", "cpsd") if k not in data.files]
            if missing:
                raise InputFileError(str(path), f"missing array {missing[0]!r} (a random target .npz holds f and "
                                     f"cpsd; it has {', '.join(data.files) or 'none'})")
            f, S = np.asarray(data["f"]), np.asarray(data["cpsd"])
    except (OSError, ValueError) as exc:
        raise InputFileError(str(path), f"cannot read as .npz: {exc}") from None
    if not np.issubdtype(f.dtype, np.number) or not np.issubdtype(S.dtype, np.number):
        raise InputFileError(str(path), "f and cpsd must be numeric arrays")
    lines = (f > 0) if f.ndim == 1 else None
    if lines is not None and S.ndim == 3 and S.shape[0] == f.size and not lines[0]:
        f, S = f[lines], S[lines]          # a DC line (Rattlesnake's f starts at 0) carries no random target
    try:
        return SpectralTarget(f.astype(float), S.astype(complex))
    except MicrovibError as exc:
        raise InputFileError(str(path), str(exc).replace("the target: ", "")) from None


def write_spectral_target(path, target: SpectralTarget) -> None:
    """Write ``target`` as an ``.npz`` of ``f`` and ``cpsd`` (atomically)."""
    with atomic_output(Path(path), "wb") as fh:
        np.savez(fh, f=target.frequencies, cpsd=target.cpsd)
