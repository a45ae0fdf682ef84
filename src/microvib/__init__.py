"""microvib: model and drive planning for Gough-Stewart micro-vibration simulators.

The physics modules (:mod:`~microvib.kinematics`, :mod:`~microvib.dynamics`,
:mod:`~microvib.modes`, ...) take and return SI arrays with a leading sample
axis; :mod:`~microvib.config` reads model files; the command line lives in
:mod:`~microvib.cli`.
"""

from .config import load_model
from .errors import InputFileError, LimitError, MicrovibError, ModelError
from .model import Simulator

__version__ = "0.1.0"

__all__ = ["Simulator", "load_model", "MicrovibError", "ModelError", "InputFileError", "LimitError"]
