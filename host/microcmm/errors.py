"""The exceptions a user of microcmm can meet, each saying what was wrong and where."""

from __future__ import annotations


class MicroCMMError(Exception):
    """Base of every error microcmm raises on purpose."""


class MachineFileError(MicroCMMError, ValueError):
    """A machine file is unreadable, incomplete or inconsistent."""

    def __init__(self, source: str, field: str | None, reason: str):
        """``field`` None: the whole file (unreadable, not TOML)."""
        self.source, self.field, self.reason = source, field, reason
        super().__init__(f"{source}: {reason}" if field is None else f"{source}: field '{field}': {reason}")


class ReachError(MicroCMMError, ValueError):
    """A target or a motor position breaks a limit of the machine (nothing was moved)."""

    def __init__(self, message: str, violations: list[str]):
        self.violations = violations
        super().__init__(message)


class ConvergenceError(MicroCMMError, ArithmeticError):
    """An iterative kinematic solution did not converge within its iteration limit."""


class UnknownNameError(MicroCMMError, ValueError):
    """A name (an estimator, a budget, a kind) that is not one of the known ones."""
