"""``[measurement]`` tables: how a machine is measured (transducer, chain, noise, latency), as a rig file or a
model file declares it, read into a :class:`~microvib.machine.rig.VirtualRig`."""

from __future__ import annotations

from ..errors import ModelError
from ..mechanics.model import Simulator
from .plate_file import plate_from_dict
from .toml_values import array, number, per_channel, refuse_unknown


#: key -> unit of a rig file's ``[measurement]`` table (``plate`` is a sub-table).
MEASUREMENT_KEYS = {
    "kind": "", "sensitivity": "relative", "cross_talk": "", "natural_frequency": "Hz", "damping_ratio": "",
    "noise_density": "N/sqrt(Hz), N m/sqrt(Hz)", "anti_alias_hz": "Hz", "anti_alias_order": "", "latency": "s",
    "oversampling": "", "seed": "", "plate": "", "mount_frequency": "Hz", "mount_damping_ratio": "",
    "output_matrix": "", "fidelity": "",
}


def rig_from_table(simulator: Simulator, table: dict, path=None):
    """The :class:`~microvib.machine.rig.VirtualRig` of ``simulator`` measured as a ``[measurement]`` table says, its
    drive through ``path`` (a :class:`~microvib.machine.drive_path.DrivePath`; the default hold when None)."""
    from ..machine.drive_path import DEFAULT_PATH
    from ..machine.linear_mechanics import check_fidelity
    from ..machine.rig import VirtualRig

    if not isinstance(table, dict):
        raise ModelError("measurement", "must be a table")
    refuse_unknown(table, MEASUREMENT_KEYS, "measurement")
    kind = table.get("kind", "ideal")
    if kind not in ("ideal", "plate"):
        raise ModelError("measurement.kind", f"must be 'ideal' or 'plate', got {kind!r}")
    if (kind == "plate") != ("plate" in table):
        raise ModelError("measurement.plate", "kind = 'plate' goes with a [measurement.plate] table, and only it")
    plate = plate_from_dict(table["plate"], "measurement.plate") if kind == "plate" else None
    channels = 6 if plate is None else 8
    options = {}
    for key, name in (("sensitivity", "sensitivity_error"), ("natural_frequency", "natural_frequency"),
                      ("damping_ratio", "damping_ratio"), ("noise_density", "noise_density")):
        if key in table:
            options[name] = per_channel("measurement", key, table[key], channels)
    if "cross_talk" in table:
        matrix = array("measurement", "cross_talk", table["cross_talk"], f"a {channels}x{channels} matrix")
        if matrix.shape != (channels, channels):
            raise ModelError("measurement.cross_talk", f"must be a {channels}x{channels} matrix, got shape "
                                                       f"{matrix.shape}")
        options["cross_talk"] = matrix
    if "output_matrix" in table:
        matrix = array("measurement", "output_matrix", table["output_matrix"], "a 6x6 matrix")
        if matrix.shape != (6, 6):
            raise ModelError("measurement.output_matrix", f"must be a 6x6 matrix, got shape {matrix.shape}")
        options["output_matrix"] = matrix
    for key in ("anti_alias_hz", "latency", "mount_frequency", "mount_damping_ratio"):
        if key in table:
            options[key] = number("measurement", key, table[key])
    if "fidelity" in table:
        options["fidelity"] = check_fidelity(table["fidelity"], "measurement.fidelity", ModelError)
    for key in ("anti_alias_order", "oversampling", "seed"):
        if key in table:
            value = table[key]
            if isinstance(value, bool) or not isinstance(value, int) or value < (0 if key == "seed" else 1):
                raise ModelError(f"measurement.{key}", f"must be a whole number, got {value!r}")
            options[key] = value
    rig = VirtualRig(simulator, plate, path=DEFAULT_PATH if path is None else path, **options)
    rig._chains(20_000.0)         # validates the chain's settings now, naming the key
    return rig
