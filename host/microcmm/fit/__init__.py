"""Orthogonal-distance least-squares fits of geometric features (NIST ATS, Shakarji 1998).

Each fit takes points ``(n, 3)`` mm and, optionally, their covariances ``(n, 3, 3)`` mm², and
returns a :class:`Fit`: the parameters, the signed orthogonal residuals, the form error and
the covariance of a minimal parameter set. An algebraic fit only seeds the geometric one:
alone it is biased on partial features.
"""

from .feature import Fit, UnderConstrained
from .line import fit_line
from .plane import fit_plane
from .sphere import fit_sphere

__all__ = ["Fit", "UnderConstrained", "fit_line", "fit_plane", "fit_sphere"]
