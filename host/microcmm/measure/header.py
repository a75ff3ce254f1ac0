"""What a report must say before its numbers: which program (and its hash), which part, who
measured it and when, on which machine file (and its hash) in which calibration state, with which
probe, at which temperature, with which estimator and error budget. The report, the QIF export and
the web page's reports all take it from here."""

from __future__ import annotations

import getpass
import time
from dataclasses import asdict, dataclass, field

from ..estimate import DEFAULT_ESTIMATOR

NO_TEMPERATURE = ("not measured (no [thermal] in the machine file, or no sensor): the machine file's geometry "
                  "is taken at 20 °C")


def iso_utc(t_s: float) -> str:
    """``2026-12-17T03:04:05Z`` of a Unix time (s)."""
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t_s))


def calibration_state(machine) -> dict:
    """``{"state": "calibrated" | "uncalibrated", "method", "date", "base_sha256", "inputs"}`` of a machine file."""
    cal = machine.calibration
    if not cal:
        return {"state": "uncalibrated", "note": "design or as-built values, not identified on this machine"}
    return {"state": "calibrated", **{k: cal[k] for k in ("method", "date", "base_sha256", "inputs") if k in cal}}


def probe_state(machine) -> dict:
    """The probe as the machine file states it, and whether a qualification measured its ball."""
    p, q = machine.probe, machine.probe.qualification
    text = ("not qualified: the nominal ball diameter of the machine file" if q is None else
            f"qualified {q.get('date', '?')} on {q.get('sphere', '?')}: effective ball {p.ball_diameter:.5f} mm, "
            f"U {2 * q['u']:.5f} mm (k = 2), stated {p.nominal_ball_diameter:g} mm")
    return {"model": p.model, "ball_diameter_mm": p.ball_diameter, "stylus_length_mm": p.stylus_length,
            "qualification": text}


@dataclass
class Header:
    program: str
    program_file: str
    program_sha256: str
    part: str
    serial: str
    operator: str
    started: str  # ISO 8601, UTC
    ended: str
    machine: str
    machine_file: str
    machine_sha256: str
    calibration: dict
    probe: dict
    estimator: str
    budget: str
    coordinates: str = "machine"
    temperature: str = NO_TEMPERATURE
    extra: dict = field(default_factory=dict)
    run: int | None = None  # the journal's run id
    run_state: str = "complete"  # of journal.RUN_STATES, or "unrecorded" (a journal before runs)

    @property
    def incomplete(self) -> bool:
        return self.run_state not in ("complete", "unrecorded")

    def as_dict(self) -> dict:
        return asdict(self)

    def lines(self) -> list[tuple[str, str]]:
        """``(label, text)`` pairs in the order a report prints them."""
        cal = self.calibration
        cal_text = cal["state"] if cal["state"] == "uncalibrated" else (
            f"calibrated ({cal.get('method', '?')}, {cal.get('date', '?')})")
        run = ("—" if self.run is None else f"{self.run}") + (
            f" — INCOMPLETE: the run was {self.run_state}; its results are partial" if self.incomplete else
            f" ({self.run_state})")
        return [("program", f"{self.program} ({self.program_file}, sha256 {self.program_sha256[:16]}…)"),
                ("run", run),
                ("part", self.part or "—"), ("serial number", self.serial or "—"), ("operator", self.operator),
                ("measured", f"{self.started} to {self.ended}"),
                ("machine", f"{self.machine} ({self.machine_file}, sha256 {self.machine_sha256[:16]}…)"),
                ("calibration", cal_text),
                ("probe", f"{self.probe['model']}, ball {self.probe['ball_diameter_mm']:g} mm; "
                          f"{self.probe['qualification']}"),
                ("coordinates", self.coordinates),
                ("temperature", self.temperature),
                ("uncertainty", f"estimator {self.estimator}, the {self.budget} error budget; U with k = 2")]


def make(program, machine, started_s: float, ended_s: float, operator: str | None = None, serial: str = "",
         estimator: str = DEFAULT_ESTIMATOR, budget: str = "prototype", thermal: dict | None = None,
         run: int | None = None, run_state: str = "complete") -> Header:
    """The header of one run of ``program`` on ``machine`` between two Unix times (s); the operator
    defaults to the login name; ``thermal``: the run's temperatures (``run.thermal_summary``), if measured;
    ``run``, ``run_state``: the journal's record of the run."""
    return Header(program.name, program.source, program.sha256, program.part, serial,
                  operator or getpass.getuser(), iso_utc(started_s), iso_utc(ended_s), machine.name, machine.source,
                  machine.sha256, calibration_state(machine), probe_state(machine), estimator, budget,
                  coordinates(program), thermal_line(thermal, program.settings.part_cte_per_K) or NO_TEMPERATURE,
                  run=run, run_state=run_state)


def thermal_line(th: dict | None, part_cte_per_K: float | None) -> str:
    """The report's line on temperature: what the sensors read over the run and what was corrected."""
    if th is None:
        return ""
    def rng(v, fmt):
        lo, hi = f"{v[0]:{fmt}}", f"{v[1]:{fmt}}"
        return lo if lo == hi else f"{lo} … {hi}"

    part = (f"sizes scaled to 20 °C by {rng(th['part_scale_ppm'], '+.1f')} ppm (part_cte_per_K {part_cte_per_K:g})"
            if part_cte_per_K is not None else "no part coefficient given: sizes as measured at that temperature")
    return (f"temperature: legs {rng(th['leg_C'], '.2f')} °C (drift {th['leg_C'][1] - th['leg_C'][0]:.2f} K), "
            f"laser readings corrected to 20 °C by {rng(th['leg_correction_um'], '+.1f')} µm; "
            f"part {rng(th['part_C'], '.2f')} °C, {part}")


def coordinates(program) -> str:
    """In which coordinates the results are: the machine's, or the part's (aligned, or placed nominally)."""
    a = program.alignment
    if a is not None:
        return (f"part, aligned: primary {a.primary}, secondary {a.secondary}, origin from "
                f"{', '.join(a.origin)}")
    return "part, by the nominal placement (not measured)" if program.placement is not None else "machine"
