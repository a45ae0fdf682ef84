"""Files at the edge of the package: text input, time series, targets, atomic output, provenance, drives.

* :mod:`.series`: drives and wrenches, CSV or ``.npy``, block by block.
* :mod:`.targets`: tone tables, time series and wheels, by suffix and header.
* :mod:`.output`: atomic writes; outputs that would overwrite an input are refused.
* :mod:`.provenance`: the JSON sidecars and the drive -> wrench -> comparison chain.
* :mod:`.drive`: a plan written with its provenance, limits checked on what is written.
* :mod:`.frf`: identified responses (``FRF.npz``), read with every field checked.

Model and wheel files (TOML) are read by :mod:`microvib.config`.
"""

from .drive import PLANNERS, write_planned_drive
from .frf import read_frf
from .output import atomic_output, check_outputs, same_file, write_bytes, write_json, write_text
from .provenance import (BUILTIN_TARGET, compared_target, read_sidecar, sidecar, target_provenance,
                         wrench_provenance, wrench_provenance_chain)
from .series import (COMMAND_COLUMNS, LEG_COLUMNS, SERIES_BLOCK, UNIFORM_RTOL, SeriesReader, SeriesWriter,
                     drive_columns, read_drive, read_played, read_wrench, write_columns, write_drive_stream)
from .targets import (TARGET_KINDS, default_target, read_sampled_target, read_target, read_tone_table, target_kind,
                      target_sha256)
from ..textfile import read_text

__all__ = ["BUILTIN_TARGET", "COMMAND_COLUMNS", "LEG_COLUMNS", "drive_columns", "PLANNERS", "SERIES_BLOCK", "TARGET_KINDS", "UNIFORM_RTOL", "SeriesReader",
           "compared_target", "wrench_provenance_chain",
           "SeriesWriter", "atomic_output", "check_outputs", "default_target", "read_drive", "read_frf", "read_played", "read_sampled_target",
           "read_sidecar", "read_target", "read_text", "read_tone_table", "read_wrench", "same_file", "sidecar",
           "target_kind", "target_provenance", "target_sha256", "wrench_provenance", "write_bytes", "write_columns",
           "write_drive_stream", "write_json", "write_planned_drive", "write_text"]
