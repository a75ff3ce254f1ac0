"""Measuring parts: programs (``program``), where to probe (``strategy``), running them (``run``),
characteristics with uncertainties (``results``), reports (``report``), a daemon as the prober
(``remote``)."""

from .program import Program, ProgramError, load
from .run import LocalProber, Measured, Results, evaluate, measure

__all__ = ["LocalProber", "Measured", "Program", "ProgramError", "Results", "evaluate", "load", "measure"]
