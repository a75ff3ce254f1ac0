"""Probe qualification (ISO 10360-5 practice): the effective diameter of the stylus ball, from a
reference sphere of certified diameter measured with the ball the machine file states.

Every probed point is the ball centre moved by the ball's radius towards the surface; a ball that
is effectively smaller (its true size, and the pre-travel before the trigger) makes an outer
sphere measure smaller by twice the difference: ``d_eff = d_stated + (D_measured − D_certified)``,
with ``U(d_eff)² = U(D_measured)² + U(D_certified)²``. The sphere's form is the probing error
P_FTU beside it. Later probing compensates ``d_eff`` (the machine file's ``[probe.qualification]``).
"""

from __future__ import annotations

from ..errors import MicroCMMError
from .header import iso_utc


def check(program) -> None:
    """Refuse, before any motor moves, a program a probe qualification cannot use: it needs a sphere
    with a certified diameter (MicroCMMError naming the file)."""
    if not any(f.kind == "sphere" and "certified" in f.nominal for f in program.features):
        raise MicroCMMError(f"{program.source}: a probe qualification needs a sphere with "
                            f"certified_diameter_mm (its certificate's diameter); nothing was probed")


def probe(res, machine, now_s: float) -> dict:
    """The qualification from results ``res`` of a program whose first certified sphere was measured."""
    check(res.program)
    f = [f for f in res.features if f.feature.kind == "sphere" and "certified" in f.feature.nominal][0]
    if f.fit is None:
        raise MicroCMMError(f"the reference sphere '{f.feature.name}' was not determined: {f.error}")
    (row,) = [r for r in res.rows if r.feature == f.feature.name and r.characteristic == "diameter"]
    certified, u_cert = f.feature.nominal["certified"]
    stated = machine.probe.ball_diameter
    return {"effective_ball_diameter_mm": stated + (row.measured - certified),
            "U_mm": float((row.U95 ** 2 + u_cert ** 2) ** 0.5), "stated_ball_diameter_mm": stated,
            "sphere": f.feature.name, "certified_diameter_mm": certified, "certified_U_mm": u_cert,
            "measured_diameter_mm": row.measured, "measured_U_mm": row.U95, "probing_form_mm": f.fit.form,
            "points": len(f.points), "date": iso_utc(now_s), "program_sha256": res.program.sha256}
