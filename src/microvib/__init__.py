"""microvib: model, drive planning and the closed loop for Gough-Stewart micro-vibration simulators.

The package is layered; each layer imports only the ones before it:

=====================  ==========================================================================
:mod:`.errors`         the exceptions every layer raises
:mod:`.mechanics`      the machine's physics: model, kinematics, dynamics, compiled kernels, small
                       motion, normal modes, simulation in time, continuous linear systems
:mod:`.disturbance`    what it reproduces: target wrenches, wheels, tone and series comparison,
                       order tracking
:mod:`.machine`        the machine as built and measured: drive path, measuring chain, force plate,
                       the virtual rig, the MuJoCo engine
:mod:`.planning`       from a target wrench to the drive
:mod:`.loop`           identification, calibration, iteration and the closed loop on a machine
:mod:`.files`          every file kind's reader and writer, model files included, and players
:mod:`.report`         the reproduce and campaign reports, figures
:mod:`.campaign`,      the loop with its files; benchmarks
:mod:`.bench`
:mod:`.cli`            the command line: parses, calls, prints
=====================  ==========================================================================

The public names below are imported on first use, so ``import microvib`` stays light.
"""

from ._aliases import install as _install_aliases
from .errors import InputFileError, LimitError, MicrovibError, ModelError

_install_aliases()

__version__ = "0.2.0"

#: public name -> the module that defines it
_PUBLIC = {
    "load_model": "files.model_file", "load_rig": "files.rig_file", "Simulator": "mechanics.model",
    "normal_modes": "mechanics.modes", "simulate": "mechanics.simulation", "DriveSignal": "mechanics.simulation",
    "base_wrench": "mechanics.dynamics", "inverse_dynamics": "mechanics.dynamics",
    "ToneTable": "disturbance.targets", "compare_tones": "disturbance.spectrum",
    "plan_exact": "planning", "DrivePath": "machine.drive_path", "VirtualRig": "machine.rig",
    "RigPlayer": "machine.rig_player", "ClosedLoop": "loop.closed_loop", "LoopSettings": "loop.closed_loop",
    "calibrate": "loop.calibration", "estimate_frf": "loop.identification", "run_campaign": "campaign",
    "default_target": "files", "SpectralTarget": "disturbance.spectral_target",
    "RandomSettings": "loop.random_control",
}

__all__ = ["InputFileError", "LimitError", "MicrovibError", "ModelError", *_PUBLIC]


def __getattr__(name):
    if name in _PUBLIC:
        import importlib
        value = getattr(importlib.import_module(f".{_PUBLIC[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'microvib' has no attribute {name!r}")
