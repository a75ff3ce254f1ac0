"""Feature kinds, one object each, behind one registry: every caller (the program reader, the
runner's travel, the results, acceptance, the web page) asks ``KINDS[name]``; a kind with no
entry here does not exist anywhere. The numerical cores are the ``microcmm.fit`` functions."""

from .base import Kind
from .cone import Cone
from .flat import Line, Plane, Point
from .round import Circle, Cylinder, Sphere

KINDS: dict[str, Kind] = {k.name: k for k in (Point(), Line(), Plane(), Circle(), Sphere(), Cylinder(), Cone())}

__all__ = ["KINDS", "Kind"]
