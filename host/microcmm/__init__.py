"""microcmm: control and metrology software for a tetrahedron parallel-kinematic micro-CMM."""

from .errors import ConvergenceError, MachineFileError, MicroCMMError, ReachError

__all__ = ["Machine", "MachineFileError", "MicroCMMError", "ReachError", "ConvergenceError"]
__version__ = "0.1.0"


def __getattr__(name: str):
    # ``microcmm.Machine`` loads numpy and the kinematics when first asked for, so that
    # ``import microcmm`` (the CLI's start, ``--help``, ``--version``) stays quick
    if name == "Machine":
        from .machine import Machine

        return Machine
    raise AttributeError(f"module 'microcmm' has no attribute {name!r}")
