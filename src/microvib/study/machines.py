"""The machines of a study: drawn from tolerances (``rig draw``'s seeds 0 .. N-1) or swept over design keys.

Each machine is a rig file's text (what ``rig draw`` writes, or the design with the swept keys changed) with
what identifies it (its seed, or the swept keys' values) and, for drawn machines, what was drawn
(:data:`microvib.files.rig_file.DRAWN`). The texts are made where the study starts (milliseconds each), so
the workers need no file of the study's.
"""

from __future__ import annotations

import copy
import itertools
from dataclasses import dataclass

import numpy as np

from ..errors import ModelError, RequestError
from ..files.model_file import SCHEMA, LoadedModel, declared_path, model_file_text, simulator_from_dict
from ..files.rig_file import draw_rig


@dataclass(frozen=True)
class Machine:
    """One machine of a study."""

    index: int          #: its row, 0 ..
    key: dict           #: what identifies it: ``{"seed": i}`` or ``{"geometry.height": 0.21, ...}``
    drawn: dict         #: the drawn figures (:data:`~microvib.files.rig_file.DRAWN`), empty for a sweep
    rig_text: str       #: its rig file


@dataclass(frozen=True)
class Sweep:
    """One swept design key: ``section.key`` from ``low`` to ``high`` in ``count`` steps (both ends included)."""

    key: str
    low: float
    high: float
    count: int

    @property
    def values(self) -> np.ndarray:
        return np.linspace(self.low, self.high, self.count)


def parse_sweep(text: str) -> Sweep:
    """``KEY=LO:HI:N`` (``legs.stiffness=1.4e4:1.8e4:5``) as a :class:`Sweep`; errors name the part at fault."""
    if text.count("=") != 1:
        raise RequestError("sweep", f"expected KEY=LO:HI:N (legs.stiffness=1.4e4:1.8e4:5), got {text!r}")
    key, spec = (part.strip() for part in text.split("="))
    section, _, name = key.partition(".")
    if section not in SCHEMA or name not in SCHEMA[section]:
        raise RequestError("sweep", f"{key!r} is not a model file key (section.key, e.g. geometry.height)")
    if SCHEMA[section][name][2] != "number":
        raise RequestError("sweep", f"{key!r} is not a single number and cannot be swept")
    parts = spec.split(":")
    if len(parts) != 3:
        raise RequestError("sweep", f"{key}: expected LO:HI:N, got {spec!r}")
    try:
        low, high, count = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise RequestError("sweep", f"{key}: LO and HI must be numbers and N a whole number, got {spec!r}") from None
    if not (np.isfinite(low) and np.isfinite(high)) or count < 1 or (count > 1 and low == high):
        raise RequestError("sweep", f"{key}: need finite LO != HI and N >= 1 (N = 1 takes LO), got {spec!r}")
    return Sweep(key, low, high, count)


def drawn_machines(design: LoadedModel, tolerances, samples: int) -> list[Machine]:
    """Machines ``rig draw --tolerances TOL --seed i`` gives for ``i`` in 0 .. samples-1."""
    if not (isinstance(samples, int) and samples >= 1):
        raise RequestError("samples", f"must be a whole number >= 1, got {samples!r}")
    machines = []
    for seed in range(samples):
        drawn = draw_rig(design, tolerances, seed)
        machines.append(Machine(seed, {"seed": seed}, drawn.drawn, drawn.text))
    return machines


def swept_machines(design: LoadedModel, sweeps: list[Sweep]) -> list[Machine]:
    """The design with every combination of the swept keys' values (the first key slowest); each measured by
    the design's own ``[measurement]`` chain, or ideally without one."""
    keys = [s.key for s in sweeps]
    if len(set(keys)) != len(keys):
        raise RequestError("sweep", f"a key is swept twice: {', '.join(keys)}")
    measurement, path = design.values.get("measurement"), declared_path(design)
    machines = []
    for index, combination in enumerate(itertools.product(*(s.values for s in sweeps))):
        values = copy.deepcopy({k: v for k, v in design.values.items() if k != "measurement"})
        for key, value in zip(keys, combination):
            section, name = key.split(".")
            values.setdefault(section, {})[name] = float(value)
        label = ", ".join(f"{k} = {v:g}" for k, v in zip(keys, combination))
        try:
            machine = simulator_from_dict(values)
        except ModelError as exc:
            raise RequestError("sweep", f"the machine with {label} is not a valid model: {exc}") from None
        text = model_file_text(machine, f"{design.source} with {label}.", measurement, path)
        machines.append(Machine(index, dict(zip(keys, map(float, combination))), {}, text))
    return machines
