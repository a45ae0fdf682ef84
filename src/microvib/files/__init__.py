"""Every file kind's reader and writer (the edge of the package: imports the layers below it, never the CLI).

* :mod:`.toml_values`, :mod:`.model_file`, :mod:`.measurement_table`, :mod:`.rig_file`, :mod:`.wheel_file`,
  :mod:`.plate_file`: the TOML files (models, rigs and tolerances, wheels, plates), errors naming file and key;
* :mod:`.textfile`: UTF-8 text input, errors naming the line;
* :mod:`.series`: drives and wrenches, CSV or ``.npy``, block by block;
* :mod:`.targets`: tone tables, time series and wheels, by suffix and header;
* :mod:`.frf`: identified responses (``FRF.npz``), read with every field checked;
* :mod:`.output`: atomic writes; outputs that would overwrite an input (or its sidecar) are refused;
* :mod:`.provenance`: the JSON sidecars and the drive -> wrench -> comparison chain;
* :mod:`.drive`: a plan written with its provenance, limits checked on what is written;
* :mod:`.players`: your acquisition command as a player; :mod:`.stream_protocol`, :mod:`.stream_player`,
  :mod:`.rig_server`: a player that streams, block by block, and the virtual rig behind one;
* :mod:`.channels`, :mod:`.uff`, :mod:`.rattlesnake_nc`, :mod:`.export`: the field's exchange formats (UFF 58
  and Rattlesnake's netCDF4 layout), written and read wherever a record is read.
"""

from .drive import PLANNERS, write_planned_drive
from .envelope_table import ENVELOPE_COLUMNS, write_envelope
from .frf import read_frf
from .measurement_table import MEASUREMENT_KEYS, rig_from_table
from .model_file import (SCHEMA, LoadedModel, declared_path, default_model_text, describe, load_model, model_file_text,
                         simulator_from_dict)
from .output import atomic_output, check_outputs, same_file, write_bytes, write_json, write_text
from .plate_file import load_plate, plate_from_dict
from .provenance import (BUILTIN_TARGET, compared_target, read_played, read_sidecar, sidecar, target_provenance,
                         wrench_provenance, wrench_provenance_chain)
from .rig_file import (DRAWN, TOLERANCE_KEYS, DrawnRig, LoadedRig, declared_chain, draw_rig, draw_rig_text, load_rig,
                       load_rig_text, model_rig, read_tolerances)
from .series import (COMMAND_COLUMNS, LEG_COLUMNS, SERIES_BLOCK, UNIFORM_RTOL, SeriesReader, SeriesWriter,
                     drive_columns, read_drive, read_wrench, write_columns, write_drive_stream)
from .targets import (TARGET_KINDS, default_target, read_sampled_target, read_target, read_tone_table, target_kind,
                      target_sha256)
from .textfile import read_text
from .wheel_file import default_wheel_path, load_wheel

__all__ = [
    "DRAWN", "DrawnRig", "ENVELOPE_COLUMNS", "draw_rig", "load_rig_text", "write_envelope",
    "BUILTIN_TARGET", "COMMAND_COLUMNS", "LEG_COLUMNS", "MEASUREMENT_KEYS", "PLANNERS", "SCHEMA", "SERIES_BLOCK",
    "TARGET_KINDS", "TOLERANCE_KEYS", "UNIFORM_RTOL", "LoadedModel", "LoadedRig", "SeriesReader", "SeriesWriter",
    "atomic_output", "check_outputs", "compared_target", "declared_chain", "declared_path", "default_model_text",
    "default_target", "default_wheel_path", "describe", "draw_rig_text", "drive_columns", "load_model", "load_plate",
    "load_rig", "load_wheel", "model_file_text", "model_rig", "plate_from_dict", "read_drive", "read_frf",
    "read_played", "read_sampled_target", "read_sidecar", "read_target", "read_text", "read_tolerances",
    "read_tone_table", "read_wrench", "rig_from_table", "same_file", "sidecar", "simulator_from_dict",
    "target_kind", "target_provenance", "target_sha256", "wrench_provenance", "wrench_provenance_chain",
    "write_bytes", "write_columns", "write_drive_stream", "write_json", "write_planned_drive", "write_text",
]
