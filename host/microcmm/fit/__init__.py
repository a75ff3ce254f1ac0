"""Orthogonal-distance least-squares fits of geometric features (NIST ATS, Shakarji 1998).

Each fit takes points ``(n, 3)`` mm and, optionally, their covariances ``(n, 3, 3)`` mm², and
returns a :class:`Fit`: the parameters, the signed orthogonal residuals, the form error and
the covariance of a minimal parameter set. An algebraic fit only seeds the geometric one:
alone it is biased on partial features. Exactly determined point sets (2 for a line, 3 for a
plane or a circle, 4 for a sphere, 5 for a cylinder, 6 for a cone) are fits with zero residuals.
Which kinds a program may name, and what else each kind knows, is ``microcmm.measure.kinds``.
"""

from .circle import fit_circle
from .cone import fit_cone
from .cylinder import fit_cylinder
from .feature import Fit, UnderConstrained
from .line import fit_line
from .plane import fit_plane
from .point import fit_point
from .sphere import fit_sphere

__all__ = ["Fit", "UnderConstrained", "fit_circle", "fit_cone", "fit_cylinder", "fit_line", "fit_plane",
           "fit_point", "fit_sphere"]
