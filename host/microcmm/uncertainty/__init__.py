"""The error model: what a measured tip position is worth (thesis 4.5 and ch. 7).

``sources`` names the 24 error sources and reads their budgets; ``estimators`` holds the
functions that turn readings into a tip (the very functions the machine uses);
``analytical`` propagates covariances through their exact first derivatives (complex step);
``montecarlo`` samples them (fixed n, or the adaptive procedure of JCGM 101 §7.9).
"""

from .analytical import AMResult, analytical
from .estimators import ESTIMATORS, Pose, pose_at
from .montecarlo import MCResult, adaptive, simulate
from .sources import LABELS, SourceVector

__all__ = ["AMResult", "analytical", "ESTIMATORS", "Pose", "pose_at", "MCResult", "adaptive", "simulate",
           "LABELS", "SourceVector"]
