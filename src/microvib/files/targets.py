"""Target files: tone tables and time series (CSV), wheels (TOML), told apart by suffix and header."""

from __future__ import annotations

import hashlib
from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import InputFileError
from ..disturbance.targets import CHANNELS, DEFAULT_PHASES_DEG, SampledTarget, ToneTable
from .series import is_npy, read_time_series
from .textfile import csv_header, read_rows


DEFAULT_TARGET_NAME = "table4_tones.csv"


def read_tone_table(path) -> ToneTable:
    """Read a tone table ``frequency_hz,Fx,...,Mz[,phase_Fx,...,phase_Mz]`` (phases in degrees).

    Without phase columns the phases are :data:`~microvib.disturbance.targets.DEFAULT_PHASES_DEG`
    (Fy lags Fx by 90 deg, My lags Mx by 90 deg, the rest 0).
    """
    phase_cols = tuple(f"phase_{c}" for c in CHANNELS)
    header, data, lines = read_rows(path, ("frequency_hz",) + CHANNELS, phase_cols)
    col = {name: j for j, name in enumerate(header)}
    freqs = data[:, col["frequency_hz"]]
    for k, f in enumerate(freqs):
        if f <= 0:
            raise InputFileError(str(path), f"frequency must be positive, got {f:g}", line=int(lines[k]),
                                 column="frequency_hz")
    _, first = np.unique(freqs, return_index=True)
    if first.size != freqs.size:
        dup = sorted(set(range(freqs.size)) - set(first.tolist()))[0]
        raise InputFileError(str(path), f"frequency {freqs[dup]:g} Hz appears twice", line=int(lines[dup]),
                             column="frequency_hz")
    amps = data[:, [col[c] for c in CHANNELS]]
    for k, c in zip(*np.nonzero(amps < 0)):
        raise InputFileError(str(path), "amplitude must not be negative (use the phase)", line=int(lines[k]),
                             column=CHANNELS[c])
    given = [c for c in phase_cols if c in col]
    if given and len(given) != 6:
        missing = [c for c in phase_cols if c not in col][0]
        raise InputFileError(str(path), f"missing column {missing!r}: give all six phase columns or none",
                             line=1)
    if given:
        phases = np.deg2rad(data[:, [col[c] for c in phase_cols]])
    else:
        phases = np.tile(np.deg2rad(DEFAULT_PHASES_DEG), (freqs.size, 1))
    return ToneTable(freqs, amps, phases)


def read_sampled_target(path) -> SampledTarget:
    """Read a time series ``time,Fx,...,Mz``, uniformly sampled."""
    time, values = read_time_series(path, CHANNELS)
    return SampledTarget(time - time[0], values)


#: The kinds of target file and how each is recognised, for error messages.
TARGET_KINDS = ("a tone table (CSV whose header starts frequency_hz,Fx,...,Mz)",
                "a time series (CSV with a header time,Fx,...,Mz)",
                "a random target (CSV of breakpoints frequency_hz,Fx_asd,...; or an .npz of f and cpsd)",
                "a wheel (a .toml file with a [wheel] table)")


def target_kind(path) -> str:
    """``"wheel"``, ``"tones"``, ``"series"`` or ``"spectral"``: the kind of a target file, from its suffix and
    header.

    The header is the first line that is neither blank nor a ``#`` comment
    (a UTF-8 byte-order mark is allowed). Raises :class:`InputFileError`
    listing the kinds when none fits.
    """
    path = Path(path)
    if path.suffix.lower() == ".toml":
        return "wheel"
    if path.suffix.lower() == ".npz":
        return "spectral"
    if is_npy(path):
        raise InputFileError(str(path), "a target is " + "; or ".join(TARGET_KINDS) + ", not a .npy file")
    line, header = csv_header(path)
    names = {h.strip() for h in header}
    from .spectral_target_file import is_spectral_header
    if is_spectral_header(names):
        return "spectral"
    if "frequency_hz" in names and "time" not in names:
        return "tones"
    if "time" in names and "frequency_hz" not in names:
        return "series"
    raise InputFileError(str(path), "cannot tell what kind of target this is from its header "
                         f"({','.join(h.strip() for h in header)[:80]}): a target is " + "; or ".join(TARGET_KINDS),
                         line=line)


def read_target(path, mount_point=(0.0, 0.0, 0.0), *, resolution: float | None = None):
    """Any target file: tone table, time series, wheel or random target (:func:`target_kind`); Table 4 when
    ``path`` is None.

    ``mount_point`` [m] is the point in {B} about which a wheel's moments
    are taken (the model's ``mount_point``); ``resolution`` [Hz] the line spacing of a random target read
    from breakpoints (1 Hz when None).
    """
    if path is None:
        return default_target()
    kind = target_kind(path)
    if kind == "spectral":
        from .spectral_target_file import DEFAULT_RESOLUTION, read_spectral_target
        return read_spectral_target(path, DEFAULT_RESOLUTION if resolution is None else resolution)
    if kind == "wheel":
        from .wheel_file import load_wheel
        return load_wheel(path, mount_point)
    if kind == "series":
        return read_sampled_target(path)
    return read_tone_table(path)


def target_sha256(path) -> str:
    """SHA-256 of a target file's bytes (of the built-in Table 4 when ``path`` is None), for provenance."""
    if path is None:
        data = resources.files("microvib.data").joinpath(DEFAULT_TARGET_NAME).read_bytes()
    else:
        try:
            data = Path(path).read_bytes()
        except OSError as exc:
            raise InputFileError(str(path), f"cannot read: {exc.strerror or exc}") from None
    return hashlib.sha256(data).hexdigest()


def default_target() -> ToneTable:
    """The paper's Table 4 with the default phases."""
    with resources.as_file(resources.files("microvib.data").joinpath(DEFAULT_TARGET_NAME)) as p:
        return read_tone_table(p)
