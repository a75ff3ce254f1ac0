"""Acceptance tests as a user runs them on a machine: ISO 10360-5 probing error (the form of a
25-point least-squares sphere) and ISO 10360-2 style length measuring errors (each calibrated
length measured ``length_repeats`` times, every error against E_L,MPE = A + L / K); and every
probed point's error against the nominal surface beside the error model's prediction for it.

Each length's verdict follows the decision rule of ISO 14253-1 with the test's U stated: *pass*
when |E| + U ≤ MPE (conformance proven), *fail* when |E| − U > MPE, *inconclusive* between; the
probing form, which has no U here, is judged on its value. The test passes only when every
verdict is *pass*, fails when any is *fail*, and is inconclusive otherwise (a machine whose U is
larger than its MPE cannot be accepted, however small its errors: calibrate it first)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .derived import distance
from .kinds import KINDS
from .report import md_row
from .results import Row
from .run import probe_feature

DECISION_RULE = ("Decision rule ISO 14253-1 with the test's U: a length passes when |E| + U ≤ MPE (conformance "
                 "proven), fails when |E| − U > MPE, and is inconclusive between; the probing form is judged on its "
                 "value. The test passes only when every verdict is pass.")

THESIS_MEAN_ERROR_MM = 0.5  # thesis Table C-2: mean error of 30 points against a master CMM


def surface_error(feature, points) -> np.ndarray:
    """Signed distances ``(n,)`` (mm) of measured points ``(n, 3)`` from the feature's nominal surface."""
    return KINDS[feature.kind].surface_error(feature.nominal, points)


def _normal_sigma(feature, result) -> np.ndarray:
    """The error model's σ (mm) of each point along its nominal surface normal."""
    n = KINDS[feature.kind].normals(feature.nominal, result.points)
    return np.sqrt(np.einsum("ni,nij,nj->n", n, result.covs, n))


def n_points(program) -> int:
    """How many points :func:`run` probes: each sphere once, each length's features every repeat."""
    by_name = {f.name: f for f in program.features}
    spheres = sum(len(f.points) for f in program.features if f.kind == "sphere")
    return spheres + program.acceptance.length_repeats * sum(len(by_name[n].points) for d in program.derived
                                                             for n in d.features)


def run(program, prober, ball_r: float, on_point=None) -> dict:
    """Probe the program's spheres once and its lengths ``length_repeats`` times; the verdicts."""
    acc = program.acceptance
    here = np.asarray(prober.where(), dtype=float)
    errors, sigmas, probing, lengths = [], [], [], []

    def probe(feature):
        nonlocal here
        r, here = probe_feature(prober, program, feature, here, ball_r, on_point)
        errors.append(surface_error(feature, r.points))
        sigmas.append(_normal_sigma(feature, r))
        return r

    by_name = {f.name: f for f in program.features}
    for f in program.features:
        if f.kind == "sphere":
            r = probe(f)
            form = None if r.fit is None else r.fit.form
            verdict = "fail" if form is None or form > acc.mpe_probing_mm else "pass"
            probing.append({"feature": f.name, "points": len(r.points), "P_FTU_mm": form,
                            "MPE_mm": acc.mpe_probing_mm, "verdict": verdict, "pass": verdict == "pass"})
    for d in program.derived:
        for rep in range(acc.length_repeats):
            a, b = (probe(by_name[n]) for n in d.features)
            if a.fit is None or b.fit is None:
                lengths.append({"length": d.name, "repeat": rep + 1, "error_mm": None, "verdict": "fail",
                                "pass": False})
                continue
            row = distance(d, a.fit, b.fit)
            err = row.measured - d.nominal
            mpe = acc.mpe_length(d.nominal)
            verdict = Row(d.name, "length error", d.nominal, row.measured, row.U95, tolerance=(-mpe, mpe)).verdict
            lengths.append({"length": d.name, "L_mm": d.nominal, "repeat": rep + 1, "measured_mm": row.measured,
                            "error_mm": err, "U95_mm": row.U95, "MPE_mm": mpe, "verdict": verdict,
                            "pass": verdict == "pass"})
    e, s = np.concatenate(errors), np.concatenate(sigmas)
    points = {"n": len(e), "mean_abs_error_mm": float(np.mean(np.abs(e))),
              "rms_error_mm": float(np.sqrt(np.mean(e * e))), "max_abs_error_mm": float(np.max(np.abs(e))),
              "mean_predicted_sigma_mm": float(np.mean(s)), "within_2_sigma": float(np.mean(np.abs(e) <= 2 * s)),
              "thesis_mean_error_mm": THESIS_MEAN_ERROR_MM}
    verdicts = {x["verdict"] for x in probing + lengths}
    verdict = "fail" if "fail" in verdicts else "inconclusive" if "inconclusive" in verdicts else "pass"
    return {"program": program.name, "probing": probing, "lengths": lengths, "points": points,
            "mpe": {"probing_mm": acc.mpe_probing_mm, "length_a_mm": acc.mpe_length_a_mm, "length_k": acc.mpe_length_k},
            "verdict": verdict, "pass": verdict == "pass"}


def write(result: dict, out_dir) -> dict:
    """``acceptance.md`` (the verdicts, each length's E, U and MPE, the decision rule) and
    ``acceptance.json`` (the whole result) in ``out_dir``; returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    um = lambda v: "—" if v is None else f"{1e3 * v:.1f}"  # noqa: E731
    md = [f"# Acceptance: {result['program']}", "", f"Verdict: **{result['verdict'].upper()}** "
          f"({result.get('budget', '?')} budget, {result.get('board', '?')} board, machine "
          f"`{result.get('machine', '?')}`)", "", DECISION_RULE, "",
          "| probing (ISO 10360-5) | points | P_FTU µm | MPE µm | verdict |", "|---|---|---|---|---|",
          *(md_row([p["feature"], str(p["points"]), um(p["P_FTU_mm"]), um(p["MPE_mm"]), p["verdict"]])
            for p in result["probing"]), "",
          "| length (ISO 10360-2) | repeat | measured mm | E µm | U µm (k = 2) | MPE µm | verdict |",
          "|---|---|---|---|---|---|---|",
          *(md_row([x["length"], str(x["repeat"]), "—" if x["error_mm"] is None else f"{x['measured_mm']:.4f}",
                    um(x["error_mm"]), um(x.get("U95_mm")), um(x.get("MPE_mm")), x["verdict"]])
            for x in result["lengths"]), ""]
    paths = {"markdown": str(out / "acceptance.md"), "json": str(out / "acceptance.json")}
    Path(paths["markdown"]).write_text("\n".join(md) + "\n")
    Path(paths["json"]).write_text(json.dumps(result, indent=1) + "\n")
    return paths
