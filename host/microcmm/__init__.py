"""microcmm: control and metrology software for a tetrahedron parallel-kinematic micro-CMM."""

from .errors import ConvergenceError, MachineFileError, MicroCMMError, ReachError
from .machine import Machine

__all__ = ["Machine", "MachineFileError", "MicroCMMError", "ReachError", "ConvergenceError"]
__version__ = "0.1.0"
