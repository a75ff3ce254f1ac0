"""Measurement programs shipped with microcmm (TOML; see ``host/docs/measuring.md``):
``demo`` (the main job's sphere and gauge block), ``iso10360`` (the virtual board's
acceptance test), ``kinds`` (every feature kind, on ``scene.KINDS_WORKPIECES``), ``aligned``
(a part aligned 3-2-1, on ``scene.ALIGNED_WORKPIECES``) and ``artefacts`` (a calibration from
artefacts, on ``scene.ARTEFACT_WORKPIECES``).
``path(name)`` finds them wherever the package is installed."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

NAMES = ("demo", "iso10360", "kinds", "aligned", "artefacts")


def path(name: str) -> Path:
    """The shipped program ``name`` (one of :data:`NAMES`)."""
    if name not in NAMES:
        raise KeyError(f"no shipped program {name!r} (shipped: {', '.join(NAMES)})")
    return Path(str(resources.files(__name__) / f"{name}.toml"))
