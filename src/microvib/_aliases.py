"""The flat module paths of microvib 0.1 (``microvib.dynamics``, ``microvib.rig``, ...), kept working.

microvib 0.2 put its modules into packages that name the layers (:mod:`microvib.mechanics`,
:mod:`microvib.disturbance`, :mod:`microvib.machine`, :mod:`microvib.loop`, :mod:`microvib.files`,
:mod:`microvib.report`). ``import microvib.dynamics`` and ``from microvib.rig import VirtualRig`` still work:
this finder answers the old name with the module at its new home (the same module object, so classes are
the same classes).
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys

#: old module (under microvib) -> its home now
MOVED = {
    "model": "mechanics.model", "actuators": "mechanics.actuators", "kinematics": "mechanics.kinematics",
    "dynamics": "mechanics.dynamics", "compiled": "mechanics.compiled", "small_motion": "mechanics.small_motion",
    "modes": "mechanics.modes", "simulation": "mechanics.simulation",
    "targets": "disturbance.targets", "wheel": "disturbance.wheel", "spectrum": "disturbance.spectrum",
    "order_tracking": "disturbance.order_tracking",
    "measurement": "machine.measurement", "plate": "machine.plate", "rig": "machine.rig", "engine": "machine.engine",
    "identification": "loop.identification", "calibration": "loop.calibration", "iteration": "loop.iteration",
    "config": "files", "textfile": "files.textfile", "players": "files.players",
    "plots": "report.plots",
}


class _Alias(importlib.abc.Loader):
    def __init__(self, target: str):
        self.target = target

    def create_module(self, spec):
        return importlib.import_module(self.target)

    def exec_module(self, module):
        pass                                   # already executed at its new home


class _Finder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):
        prefix, _, name = fullname.partition(".")
        if prefix != "microvib" or name not in MOVED:
            return None
        new = f"microvib.{MOVED[name]}"
        return importlib.machinery.ModuleSpec(fullname, _Alias(new), is_package=False)


def install() -> None:
    if not any(isinstance(f, _Finder) for f in sys.meta_path):
        sys.meta_path.append(_Finder())
