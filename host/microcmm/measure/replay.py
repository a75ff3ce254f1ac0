"""Results again from the journal: a program's newest run, every feature fitted from its journaled
points (with the covariances they were measured with), the characteristics derived as the run
derived them. What ``microcmm export`` writes afterwards comes from here, so a report or a QIF
file can be made from the record, not only while measuring."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import MicroCMMError
from ..journal import Journal, JournalError, thermal_record
from . import header
from .run import evaluate, feature_result, thermal_summary


class ReplayError(MicroCMMError, ValueError):
    """The journal has no run of this program."""


def newest_run(program, points) -> dict[str, list]:
    """The program's newest run among journal ``points`` (oldest first): walking back from the
    newest, each feature takes its points until one would take more than the program probes
    (``repeats`` × its targets), where the run before begins. ``{feature name: [journal.Point]}``."""
    want = {f.name: program.settings.repeats * len(f.points) for f in program.features}
    run = {name: [] for name in want}
    for p in reversed([p for p in points if p.program == program.name]):
        if p.feature not in run:
            continue
        if len(run[p.feature]) == want[p.feature]:
            break
        run[p.feature].insert(0, p)
    if not any(run.values()):
        raise ReplayError(f"the journal has no points of program '{program.name}'")
    return run


def results(program, journal, machine, budget: str = "prototype", operator=None, serial: str = ""):
    """``run.Results`` of the program's newest run in ``journal`` (``journal.Journal``), with U from
    the ``budget`` as a measurement gives it, and its header (start and end: the first and last
    point). The points must have been computed with ``machine``'s file and one estimator."""
    run = newest_run(program, journal.points(program=program.name))
    pts = [p for ps in run.values() for p in ps]
    shas, estimators = {p.machine_sha256 for p in pts}, {p.estimator for p in pts}
    if shas != {machine.sha256}:
        raise ReplayError(f"the run was measured with machine file sha256 {', '.join(sorted(shas))}, not "
                          f"{machine.source} ({machine.sha256[:16]}…): give that file with --machine")
    if len(estimators) != 1:
        raise ReplayError(f"the run's points were computed with several estimators: {', '.join(sorted(estimators))}")
    (estimator,) = estimators
    frs = []
    for f in program.features:
        pts = run[f.name]
        raw = [p.extra.get("motors_mm", []) + p.extra.get("lasers_mm", []) for p in pts]
        R = np.array(raw, dtype=float).reshape(-1, 6) if all(len(r) == 6 for r in raw) else None
        temps = [thermal_record(p.extra) for p in pts]
        frs.append(feature_result(program, f, [p.P for p in pts], [p.cov for p in pts],
                                  program.settings.repeats * len(f.points) - len(pts), R, temps))
    res = evaluate(program, frs, (machine, estimator, budget))
    times = [p.time_s for p in pts]
    res.header = header.make(program, machine, min(times), max(times), operator, serial, estimator, budget,
                             thermal_summary(frs))
    return res


def from_file(path, program, machine, budget: str = "prototype", operator=None, serial: str = ""):
    """:func:`results` from the journal file at ``path``; JournalError where there is none (opening
    one would make an empty journal)."""
    if not Path(path).is_file():
        raise JournalError(f"{path}: no such journal")
    with Journal(path) as j:
        return results(program, j, machine, budget, operator, serial)
