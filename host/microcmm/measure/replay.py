"""Results again from the journal: one run of a program (its newest complete one by default), every
feature fitted from its journaled points (with the covariances they were measured with), the
characteristics derived as the run derived them. What ``microcmm export`` writes afterwards comes
from here, so a report or a QIF file can be made from the record, not only while measuring."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import MicroCMMError
from ..journal import Journal, JournalError, thermal_record
from . import header
from .run import evaluate, feature_result, thermal_summary


class ReplayError(MicroCMMError, ValueError):
    """The journal has no (such, or complete) run of this program, or its points do not fit the files."""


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


def select_run(journal, program, run_id: int | None = None):
    """The run to report: ``run_id``, else the program's newest complete run (``journal.Run``); None
    for a journal written before runs were recorded (its points belong to none). ReplayError where
    the run is not this program's, or the program has runs but none complete (naming them)."""
    if run_id is not None:
        run = journal.run(run_id)
        if run is None or run.program != program.name:
            raise ReplayError(f"the journal has no run {run_id} of program '{program.name}'")
        return run
    runs = journal.runs(program.name)
    complete = [r for r in runs if r.complete]
    if complete:
        return complete[-1]
    if runs:
        listed = ", ".join(f"{r.id} ({r.state})" for r in runs[-5:])
        raise ReplayError(f"the journal has no complete run of program '{program.name}' (runs {listed}): "
                          "give one with --run ID to report it as incomplete")
    return None


def results(program, journal, machine, budget: str = "prototype", operator=None, serial: str = "",
            run_id: int | None = None):
    """``run.Results`` of one run of the program in ``journal`` (``journal.Journal``: ``run_id``, else
    its newest complete run), with U from the ``budget`` as a measurement gives it, and its header:
    the run's operator, serial, start and end and state (``operator`` and ``serial`` given here
    override what the run recorded). The points must have been computed with ``machine``'s file and
    one estimator. A journal from before runs were recorded gives its newest run by the points."""
    run = select_run(journal, program, run_id)
    if run is None:
        by_feature = newest_run(program, [p for p in journal.points(program=program.name) if p.run_id is None])
    else:
        by_feature = {f.name: [] for f in program.features}
        for p in journal.points(run_id=run.id):
            by_feature.setdefault(p.feature, []).append(p)
    every = [p for ps in by_feature.values() for p in ps]
    if not every:
        raise ReplayError(f"run {run.id} of program '{program.name}' has no points ({run.state})")
    shas, estimators = {p.machine_sha256 for p in every}, {p.estimator for p in every}
    if shas != {machine.sha256}:
        raise ReplayError(f"the run was measured with machine file sha256 {', '.join(sorted(shas))}, not "
                          f"{machine.source} ({machine.sha256[:16]}…): give that file with --machine")
    if len(estimators) != 1:
        raise ReplayError(f"the run's points were computed with several estimators: {', '.join(sorted(estimators))}")
    (estimator,) = estimators
    frs = []
    for f in program.features:
        pts = by_feature.get(f.name, [])
        # a point journaled before directions were (its motors' backlash then not known): 0
        raw = [p.extra.get("motors_mm", []) + p.extra.get("lasers_mm", []) + p.extra.get("directions", [0.0] * 3)
               for p in pts]
        R = np.array(raw, dtype=float).reshape(-1, 9) if all(len(r) == 9 for r in raw) else None
        temps = [thermal_record(p.extra) for p in pts]
        frs.append(feature_result(program, f, [p.P for p in pts], [p.cov for p in pts],
                                  max(0, program.settings.repeats * len(f.points) - len(pts)), R, temps))
    res = evaluate(program, frs, (machine, estimator, budget))
    times = [p.time_s for p in every]
    started = min(times) if run is None else run.started_s
    ended = max(times) if run is None or run.ended_s is None else run.ended_s
    res.header = header.make(program, machine, started, ended,
                             operator or (run.operator if run is not None else None) or None,
                             serial or (run.serial if run is not None else ""), estimator, budget,
                             thermal_summary(frs), run=None if run is None else run.id,
                             run_state="unrecorded" if run is None else run.state)
    return res


def from_file(path, program, machine, budget: str = "prototype", operator=None, serial: str = "",
              run_id: int | None = None):
    """:func:`results` from the journal file at ``path``; JournalError where there is none (opening
    one would make an empty journal)."""
    if not Path(path).is_file():
        raise JournalError(f"{path}: no such journal")
    with Journal(path) as j:
        return results(program, j, machine, budget, operator, serial, run_id)
