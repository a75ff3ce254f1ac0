"""Movement and measurement control (thesis 5.3.1, 5.3.2) over a controller Link.

- ``move_to``: refuses an unreachable target before anything moves; coordinated motion along
  the straight Cartesian path, cut into segments until the tip stays within ``path_tol`` of
  the line; then closed-loop correction from the lasers until within ``tol``.
- ``probe``: fast to a pre-position, slow along the approach direction with the probe armed,
  up to a stated overtravel; the point is computed at the trigger instant (latched step
  counts; laser samples interpolated there, their pipeline lag included), the ball radius
  compensated along the approach; then retract. A missed surface is a result, not an error.
"""

from __future__ import annotations

import math
from binascii import crc32
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

import cmmwire
from cmmwire.codec import BY_NAME
from cmmwire.table import (
    DONE_COMPLETE,
    DONE_EXPIRED,
    DONE_FAULT,
    DONE_PROBE,
    DONE_STOPPED,
    E_FAULT,
    SEGMENT_PROBE,
    STATE_HOMED_A,
    TEMPERATURE_NONE,
)

from . import estimate, thermal
from .errors import MicroCMMError, ReachError
from .link import Link

# the soft limits stay this far inside the travel: the controller's hard travel is in steps, and a
# motor's scale error moves its top in mm; the bottom is the home sensor, which trips a little below
# the hard bottom, so a soft limit at the sensor lies outside the hard travel once homed (and a
# second session's configure is refused)
SOFT_MARGIN_MM = 0.5
DONE_REASONS = {DONE_PROBE: "probe triggered", DONE_STOPPED: "stopped", DONE_FAULT: "fault", DONE_EXPIRED: "expired"}
RETRACT_TOL = 0.5  # mm: a retract only has to get clear of the surface, no laser correction needed
# the probing search: straight within 0.5 µm, in at most 16 armed segments (the controller queues 32),
# each ramping in 50 ms (0.5 mm/s needs 25 ms at the motors' 20 mm/s²), so the speed is nearly steady
SEARCH_PATH_TOL, SEARCH_SEGMENTS, SEARCH_RAMP_US = 5e-4, 16, 50_000
HOME_SLACK_S = 40.0  # homing's back-off and slow second approach, and margin, beyond the travel at speed
TEMPERATURE_WAIT_S = 3.0  # the controller reports its sensors once a second: the first report after a connection


class MotionError(MicroCMMError, RuntimeError):
    """The controller refused or aborted a move."""


@dataclass
class Reached:
    P: np.ndarray  # mm, as the machine measures it
    cov: np.ndarray  # mm²
    error_mm: float  # distance to the target
    corrections: int  # laser-corrected rounds after the first move
    strategy: str = "coordinated"


@dataclass
class Probed:
    hit: bool
    point: np.ndarray | None  # surface point (mm): ball centre + radius along the approach
    centre: np.ndarray | None  # ball centre at the trigger instant
    cov: np.ndarray | None
    trigger_tick: int | None
    raw: dict | None
    trigger_time: tuple | None = None  # host time (s, time.monotonic) of the trigger and its uncertainty (s)
    readings: tuple | None = None  # (motor (3,), laser (3,)) readings (mm) at the trigger, before the reading model
    # (the lasers' corrected to the reference temperature), and each motor's direction of approach (3,) ±1, 0 still
    thermal: dict | None = None  # the temperatures (°C) and the leg correction (mm) it was made with


# a probing command's defaults: the slow approach starts PREPOS_MM before the nominal contact (within
# PREPOS_RANGE_MM) and searches SEARCH_MM past it (at most the probe's overtravel)
PREPOS_MM, PREPOS_RANGE_MM, SEARCH_MM = 3.0, (0.1, 20.0), 2.0


def approach(point, direction, ball_radius: float, prepos_mm: float, overtravel_mm: float):
    """Start and end ``(3,), (3,)`` (mm, ball centre) of a probing move onto the surface ``point``.

    ``direction``: unit, into the surface. The ball touches the nominal surface with its centre
    ``ball_radius`` before it; the slow move starts ``prepos_mm`` before that contact and goes
    on ``overtravel_mm`` past it.
    """
    contact = np.asarray(point, dtype=float) - ball_radius * np.asarray(direction, dtype=float)
    return contact - prepos_mm * direction, contact + overtravel_mm * direction


def reach(machine, args: dict) -> list[tuple[np.ndarray, np.ndarray]]:
    """Where a ``move`` (``target_mm``) or a ``probe`` command (``point_mm``, ``direction``, not
    necessarily unit, ``prepos_mm``, ``overtravel_mm``) takes the tip: each end ``(3,)`` mm (a probe's
    start and end of the slow move) with the pivot heights ``(3,)`` mm there. The one check the daemon,
    the web page and the I++ server make before accepting a command: ReachError (``at_mm``: the end)
    for the first end out of reach."""
    if "target_mm" in args:
        ends = [np.asarray(args["target_mm"], dtype=float)]
    else:
        d = np.asarray(args["direction"], dtype=float)
        ends = list(approach(args["point_mm"], d / np.linalg.norm(d), machine.probe.ball_diameter / 2,
                             args["prepos_mm"], args["overtravel_mm"]))
    out = []
    for P in ends:
        try:
            out.append((P, machine.inverse(P)[0]))
        except ReachError as exc:
            raise ReachError(str(exc), exc.violations, at_mm=P) from exc
    return out


def laser_mm(codes, laser):
    """Raw 14-bit ILD codes ``(..., 3)`` -> readings (mm): ``(v · 1.02 / 16368 − 0.01) · range``
    for the machine file's ``laser``.

    MotionError names the laser when a code is one of the sensor's error codes
    (``laser.error_code_min`` and above): a lost target would otherwise read as about 101 % of
    the range."""
    codes = np.asarray(codes, dtype=float)
    bad = codes >= laser.error_code_min
    if bad.any():
        legs = sorted({"abc"[k] for k in np.nonzero(bad.reshape(-1, 3))[1]})
        raise MotionError(f"laser {', '.join(legs)} reports an error code (no target or out of range)")
    return (codes * 1.02 / 16368 - 0.01) * laser.range


def all_homed(flags: int) -> bool:
    """Whether a state's flags say every axis is homed (the position means something)."""
    return flags & (7 * STATE_HOMED_A) == 7 * STATE_HOMED_A


def ensure_homed(seq, home: bool) -> None:
    """Every path that moves the machine from a session of its own starts here: homed already,
    homed now (``home``), or MotionError before anything moves."""
    if all_homed(seq.link.fresh("state").flags):
        return
    if not home:
        raise MotionError("the machine needs homing (its position is not known): run with --home")
    seq.home()


@contextmanager
def session(url: str, machine, budget: str = "prototype", deadman_ms: int = 500, home: bool = False,
            estimator: str = estimate.DEFAULT_ESTIMATOR):
    """``with session(url, machine) as seq:`` a sequencer on the controller at ``url`` (a pyserial
    URL): the link open, the controller configured (dead-man timeout ``deadman_ms`` in the board's
    ms), homed (first homing it when ``home``; else an unhomed machine is refused); closed after."""
    with Link(url) as link:
        seq = Sequencer(link, machine, estimator=estimator, budget=budget)
        seq.configure(deadman_ms=deadman_ms)
        ensure_homed(seq, home)
        yield seq


STRATEGIES = ("coordinated", "sequential")
# one motor at a time, the tip walks a staircase round the straight path: cut the move until its
# corners stay this close (mm), inside the clearance a program keeps from the features
SEQUENTIAL_PATH_TOL = 0.5


def _off_line(P, a, b) -> float:
    """Largest distance (mm) of the points ``P (n, 3)`` from the segment ``a → b``."""
    d = b - a
    t = np.clip((P - a) @ d / max(d @ d, 1e-18), 0.0, 1.0)
    return float(np.max(np.linalg.norm(P - (a + t[:, None] * d), axis=1)))


def _single_motor_poses(z, dz, parts: int) -> np.ndarray:
    """Pivot heights ``(3 · parts, 3)`` (mm) moving a, then b, then c by ``dz / parts``, ``parts`` times."""
    out, q = [], np.array(z, dtype=float)
    for _ in range(parts):
        for axis in range(3):
            q = q.copy()
            q[axis] += dz[axis] / parts
            out.append(q)
    return np.array(out)


def path(machine, z_now, here, P, path_tol: float = 0.05, max_segments: int = 256) -> np.ndarray:
    """Pivot heights (n + 1, 3) mm for a straight move of the tip from ``here`` (as the lasers measure it)
    to ``P`` (mm), cut into as few segments (a power of two, at most ``max_segments``) as keep the file's
    tip within ``path_tol`` (mm) of the line; the first row is ``z_now``, where the pivots stand.

    The path runs through the file's kinematics from the pose the motors give, ``forward(z_now)``, to
    ``P`` shifted by that pose's difference from ``here``: on a machine off its file the two differ (by
    mm before calibration), and a path from ``inverse(here)`` would make its first segment jump the tip
    by that much at once; the shift keeps the move straight and leaves what is left to the corrections.
    Raises ReachError (before anything moves) if a pose on the way is out of reach.
    """
    z_now = np.asarray(z_now, dtype=float)
    P0 = machine.forward(z_now, check=False)[0]
    P1 = np.asarray(P, dtype=float) + (P0 - np.asarray(here, dtype=float))
    n = 1
    while True:
        t = np.linspace(0, 1, n + 1)[1:, None]
        way = P0 + t * (P1 - P0)
        z = np.concatenate([z_now[None], machine.inverse(way, z0=np.broadcast_to(z_now, way.shape).copy(),
                                                         check=True)[0]])
        mid = 0.5 * (z[1:] + z[:-1])
        Pm, _ = machine.forward(mid, check=False)
        line = P0 + (t - 0.5 / n) * (P1 - P0)
        if np.max(np.linalg.norm(Pm - line, axis=-1)) <= path_tol or n >= max_segments:
            return z
        n *= 2


class Sequencer:
    def __init__(self, link, machine, estimator: str = estimate.DEFAULT_ESTIMATOR, budget: str = "prototype",
                 speed_mm_s: float = 3.0, probe_speed_mm_s: float = 0.5, zero_mm: float | None = None,
                 strategy: str = "coordinated", abort=None):
        """``abort``: a ``threading.Event``; once set, no further segment is sent (stop wins)."""
        if strategy not in STRATEGIES:
            raise ValueError(f"unknown move strategy {strategy!r} (one of {', '.join(STRATEGIES)})")
        self.strategy = strategy
        self.link, self.m = link, machine
        self.zero = machine.motor.home if zero_mm is None else zero_mm  # motor reading (mm) at step count 0
        self.estimator, self.budget = estimator, budget
        self.speed, self.probe_speed = speed_mm_s, probe_speed_mm_s
        self.micro = machine.motor.microstep
        self.seg_id = 0
        self.abort = abort

    # ------------------------------------------------------------ readings
    def motor_mm(self, steps):
        """Motor readings (mm) from step counts (zero at the home sensor once homed)."""
        return self.zero + np.asarray(steps) * self.micro

    def heights(self, steps):
        """Pivot heights (mm) at step counts: the motor readings through the machine file's reading model."""
        return self.m.pivot_height(self.motor_mm(steps))

    def steps_for(self, z):
        """Step counts that put the pivots at heights ``z`` (mm), through the reading model's inverse."""
        return np.round((self.m.motor_reading(z) - self.zero) / self.micro).astype(int)

    def configure_fields(self, deadman_ms: int = 500, state_period_ms: int = 10) -> dict:
        """The ``configure`` command's wire fields (steps, steps/s, ms) from the machine file."""
        m = self.m
        spm = 1.0 / self.micro
        return dict(
            deadman_ms=deadman_ms, state_period_ms=state_period_ms, laser_batch=25,
            laser_period_us=int(round(1e6 / m.laser.rate)),
            travel_min=[int((m.motor.travel_min + SOFT_MARGIN_MM - m.motor.home) * spm)] * 3,
            travel_max=[int((m.motor.travel_max - SOFT_MARGIN_MM - m.motor.home) * spm)] * 3,
            speed_max=[int(m.motor.max_speed * spm)] * 3, accel_max=[int(m.motor.max_accel * spm)] * 3)

    def configured(self, config_crc: int, **kw) -> bool:
        """Whether a controller whose identity names ``config_crc`` holds this configuration."""
        return config_crc == crc32(BY_NAME["configure"].encode(self.configure_fields(**kw))) & 0xFFFFFFFF

    def configure(self, deadman_ms: int = 500, state_period_ms: int = 10):
        code = self.link.command("configure", **self.configure_fields(deadman_ms, state_period_ms))
        if code:
            raise self._refused("configure", code)

    @property
    def home_speed(self) -> int:
        """The one homing speed (steps/s): the motors' top speed from the machine file."""
        return int(self.m.motor.max_speed / self.micro)

    def home(self):
        """Home every axis; MotionError if the controller refuses, faults (its bound on travel and
        time: FAULT_HOME) or does not finish within the travel at speed and HOME_SLACK_S, after which
        it is sent stop."""
        self._check_abort()
        code = self.link.command("home", axes=7, speed=self.home_speed)
        if code:
            raise self._refused("home", code)
        m = self.m
        bound = (m.motor.travel_max - m.motor.travel_min) * 1.1 / m.motor.max_speed + HOME_SLACK_S
        try:
            done = self.link.wait_for("move_done", timeout=bound)
        except MicroCMMError:
            self.link.send("stop", flags=0)
            self.link.poll()
            raise MotionError(f"homing did not finish within {bound:.0f} s: stopped") from None
        self._ended(done, "homing")

    def jog(self, speed_mm_s, duration_ms: int) -> list[int]:
        """Each motor at ``speed_mm_s`` (3,) mm/s for ``duration_ms``; the step counts after it."""
        self._check_abort()
        code = self.link.command("jog", speed=[int(round(v / self.micro)) for v in speed_mm_s],
                                 duration_ms=duration_ms)
        if code:
            raise self._refused("jog", code)
        self._ended(self.link.wait_for("move_done", timeout=duration_ms / 1e3 + 2.0), "jog")
        return list(self.link.fresh("state").steps)

    def _check_abort(self):
        if self.abort is not None and self.abort.is_set():
            raise MotionError("stopped by the operator")

    def _fault_text(self) -> str:
        """``": <the controller's newest fault text>"``, or "" where no fault message is in the inbox."""
        faults = [m.text or cmmwire.FAULTS.get(m.code, f"fault {m.code}") for m in self.link.pending("fault")]
        return f": {faults[-1]}" if faults else ""

    def _refused(self, what: str, code: int) -> MotionError:
        """A command's refusal as an error, naming the latched fault where that is the reason."""
        why = self._fault_text() if code == E_FAULT else ""
        return MotionError(f"{what} refused: {cmmwire.ERRORS.get(code, code)}{why}")

    def _ended(self, done, what: str = "move"):
        """MotionError unless ``done`` (a move_done) says complete, with the controller's fault text."""
        if done.reason != DONE_COMPLETE:
            raise MotionError(f"{what} ended early ({DONE_REASONS.get(done.reason, done.reason)}){self._fault_text()}")

    def read(self, frames: int = 25, thermal_now: dict | None = None):
        """Motor and laser readings (mm) at rest: the state's steps, lasers averaged over ``frames``
        and corrected to the reference temperature (:meth:`thermal`, or ``thermal_now`` where given).

        Only frames sampled at or after that state's tick count: a batch that arrives after the move's
        end can still hold frames from the motion's last milliseconds (a starved controller sends
        late), and at 4 mm/s they read tens of µm off the pose."""
        self.link.drain("laser_batch")
        state = self.link.fresh("state")
        codes = []
        while len(codes) < frames:
            b = self.link.wait_for("laser_batch")
            ticks = b.first_tick + b.period_us * np.arange(len(b.samples) // 3)
            at_rest = (ticks - state.tick) % 2**32 < 2**31  # tick order across the u32 wrap
            codes += np.asarray(b.samples).reshape(-1, 3)[at_rest].tolist()
        r = laser_mm(np.array(codes[:frames]), self.m.laser).mean(axis=0)
        return self.motor_mm(state.steps), r + (thermal_now or self.thermal())["leg_correction_mm"]

    def thermal(self) -> dict:
        """The leg correction now: ``{"leg_C", "part_C" (°C or None), "leg_correction_mm" (3,), "leg_sigma_mm"}``,
        from the controller's newest temperature report; zero where the machine file has no ``[thermal]``."""
        th = self.m.thermal
        if th is None:
            return {"leg_C": None, "part_C": None, "leg_correction_mm": np.zeros(3), "leg_sigma_mm": 0.0}
        msg = self.link.newest("temperature", TEMPERATURE_WAIT_S)
        if msg is None:
            raise thermal.ThermalError(f"the machine file corrects for temperature ([thermal] in {self.m.source}) but "
                                       f"the controller reported none in {TEMPERATURE_WAIT_S:g} s")
        t = thermal.from_message(msg, TEMPERATURE_NONE)
        leg = t.channel(th.leg_sensor, "legs")
        part = t.channel(th.part_sensor, "part")
        return {"leg_C": leg, "part_C": part, "leg_correction_mm": thermal.leg_correction_mm(self.m, leg),
                "leg_sigma_mm": thermal.leg_sigma_mm(self.m, leg)}

    def tip(self, z, r, thermal_now: dict | None = None, direction=0.0):
        """``(P (3,) mm, cov (3, 3) mm²)`` from readings (lasers corrected), with what the correction leaves;
        ``direction``: each motor's direction of approach (±1, 0 not known: its backlash)."""
        sigma = (thermal_now or self.thermal())["leg_sigma_mm"]
        return estimate.tip(self.m, z, r, self.estimator, self.budget, leg_thermal_mm=sigma, direction=direction)

    def where(self):
        """The tip (mm) and its covariance as the machine measures it now."""
        th = self.thermal()
        z, r = self.read(thermal_now=th)
        return self.tip(z, r, th)

    # -------------------------------------------------------------- moves
    def _segment(self, steps, speed_mm_s, flags=0, ramp_us: int = 200_000):
        self._check_abort()
        steps = [int(s) for s in steps]
        dist = max(abs(s) for s in steps) * self.micro
        # no shorter than the motors' acceleration allows at this speed: a search's 50 ms ramp at 2 mm/s
        # asked 40 mm/s² of 20, and the controller refused the segment ("bad value")
        ramp = max(ramp_us, math.ceil(speed_mm_s / self.m.motor.max_accel * 1e6))
        # rounded up: a duration a µs short makes the peak a hair over the motors' maximum, and the
        # controller refuses the segment at exactly the advertised speed
        duration = math.ceil(dist / speed_mm_s * 1e6) + ramp
        self.seg_id = (self.seg_id + 1) & 0xFFFF
        code = self.link.command("segment", segment_id=self.seg_id, start_tick=0, duration_us=max(duration, 2 * ramp),
                                 accel_us=ramp, decel_us=ramp, steps=steps, flags=flags)
        if code:
            raise self._refused("segment", code)
        return self.seg_id, duration

    def run_to_steps(self, target_steps, speed_mm_s):
        """One segment to absolute step counts; raises MotionError unless it completes."""
        pos = np.array(self.link.fresh("state").steps)
        sid, duration = self._segment(np.asarray(target_steps) - pos, speed_mm_s)
        done = self.link.wait_for("move_done", where=lambda m: m.segment_id == sid, timeout=duration / 1e6 * 2 + 5)
        self._ended(done)


    def move_to(self, P, tol: float = 0.005, path_tol: float = 0.05, max_corrections: int = 4) -> Reached:
        """Move the tip to ``P`` (mm) by this sequencer's strategy; a target out of reach raises
        ReachError before anything moves."""
        if self.strategy == "sequential":
            return self.move_sequential(P, tol, max_rounds=max_corrections + 2)
        return self.move_coordinated(P, tol, path_tol, max_corrections)

    def move_sequential(self, P, tol: float = 0.005, max_rounds: int = 6) -> Reached:
        """The thesis's method (5.3.1): one motor at a time to the heights that put the tip at ``P``
        by the laser-measured pose, re-measured and repeated until within ``tol`` (mm).

        Each round's single-motor steps are cut into as many equal parts as keep every
        intermediate pose within the machine's limits and the tip within SEQUENTIAL_PATH_TOL of
        the straight path (checked before the round moves).
        """
        P = np.asarray(P, dtype=float)
        self.m.inverse(P)
        for k in range(max_rounds):
            got, cov = self.where()
            err = P - got
            if np.linalg.norm(err) <= tol or k == max_rounds - 1:
                return Reached(got, cov, float(np.linalg.norm(err)), max(k - 1, 0), "sequential")
            steps = np.array(self.link.fresh("state").steps)
            z = self.heights(steps)
            # first round from the IPKM, then laser-corrected increments (the measured error through J⁻¹)
            dz = self.m.inverse(P, z0=z)[0] - z if k == 0 else self.m.inverse_jacobian(z) @ err
            P0, P1 = self.m.forward(z, check=False)[0], self.m.forward(z + dz, check=False)[0]
            for parts in (1, 2, 4, 8, 16, 32, 64):
                poses = _single_motor_poses(z, dz, parts)
                tips, _ = sol = self.m.forward(poses, check=False)
                if sol.reach.ok.all() and _off_line(tips, P0, P1) <= SEQUENTIAL_PATH_TOL:
                    break
            else:
                raise MotionError("no single-motor route keeps the tip near its path and the machine within its "
                                  "limits; use the coordinated strategy")
            for q in poses:
                self.run_to_steps(self.steps_for(q), self.speed)

    def move_coordinated(self, P, tol: float = 0.005, path_tol: float = 0.05, max_corrections: int = 4) -> Reached:
        """Coordinated move to the tip ``P`` (mm), then closed-loop correction from the lasers."""
        P = np.asarray(P, dtype=float)
        self.m.inverse(P)  # ReachError before anything moves
        here, _ = self.where()
        z_now = self.heights(self.link.fresh("state").steps)
        for z in path(self.m, z_now, here, P, path_tol)[1:]:
            self.run_to_steps(self.steps_for(z), self.speed)
        for k in range(max_corrections + 1):
            got, cov = self.where()
            err = P - got
            if np.linalg.norm(err) <= tol or k == max_corrections:
                return Reached(got, cov, float(np.linalg.norm(err)), k)
            steps = np.array(self.link.fresh("state").steps)
            z = self.heights(steps)
            self.run_to_steps(self.steps_for(z + self.m.inverse_jacobian(z) @ err), self.speed)

    def probe(self, nominal, direction, prepos_mm: float = 3.0, overtravel_mm: float = 2.0) -> Probed:
        """Probe the surface point ``nominal`` (mm) approaching along ``direction`` (into the surface)."""
        d = np.asarray(direction, dtype=float)
        d /= np.linalg.norm(d)
        ball = self.m.probe.ball_diameter / 2
        start, end = approach(nominal, d, ball, prepos_mm, overtravel_mm)
        self.m.inverse(start)
        self.m.inverse(end)  # both ends reachable, or refused before moving
        reached = self.move_to(start, tol=0.05)
        pos = searched_from = np.array(self.link.fresh("state").steps)
        # the search straight along the approach from where the lasers put the tip: a segment is
        # straight in pivot heights, which bends the tip's path by 0.1 mm over 10 mm
        way = path(self.m, self.heights(pos), reached.P, reached.P + (end - start), SEARCH_PATH_TOL,
                   max_segments=SEARCH_SEGMENTS)[1:]
        code = self.link.command("arm_probe", expiry_ms=60_000)
        if code:
            raise self._refused("arm_probe", code)
        sids, total = [], 0
        for z in way:
            step_to = self.steps_for(z)
            sid, duration = self._segment(step_to - pos, self.probe_speed, flags=SEGMENT_PROBE, ramp_us=SEARCH_RAMP_US)
            sids.append(sid)
            pos, total = step_to, total + duration
        done = self.link.wait_for("move_done", where=lambda m: m.segment_id == sids[-1] or m.reason != DONE_COMPLETE,
                                  timeout=total / 1e6 * 2 + 5)
        if done.reason != DONE_PROBE:
            self._check_abort()  # stopped: no retract either
            if done.reason != DONE_COMPLETE:
                self._ended(done, "probing move")
            self.move_coordinated(start, tol=RETRACT_TOL)  # straight back off the surface, whatever the strategy
            return Probed(False, None, None, None, None, None)
        ev = self.link.wait_for("probe_event", timeout=5)
        z_trig = self.motor_mm(ev.steps)
        # each motor's direction along the search (backlash): a search is straight and short, so each motor
        # runs one way; one that did not step keeps the last move's unknown direction (0)
        came = np.sign(np.asarray(ev.steps) - searched_from).astype(float)
        th = self.thermal()
        r_trig = self.laser_at(ev, ev.trigger_tick) + th["leg_correction_mm"]
        centre, cov = self.tip(z_trig, r_trig, th, came)
        self.move_coordinated(start, tol=RETRACT_TOL)  # straight back off the surface, whatever the strategy
        when = self.link.clock.host_time(ev.trigger_tick) if self.link.clock.ready else None
        return Probed(True, centre + ball * d, centre, cov, ev.trigger_tick, ev.fields, when, (z_trig, r_trig, came),
                      {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in th.items()})

    def laser_at(self, ev, tick: int):
        """Laser readings (mm) at ``tick``, interpolated between the frames around the trigger.

        Frame k was sampled at ``frame_tick + k · period`` but describes the length ``laser.lag_frames``
        periods earlier.
        """
        period = 1e6 / self.m.laser.rate
        codes = np.array(ev.samples, dtype=float).reshape(-1, 3)
        if len(codes) < 2:
            raise MotionError(f"the probe event carries {len(codes)} laser frames: the point cannot be dated")
        t = ev.frame_tick + (np.arange(len(codes)) - self.m.laser.lag_frames) * period
        tt = ((tick - ev.frame_tick + 2**31) % 2**32 - 2**31) + ev.frame_tick  # unwrap the u32 tick
        r = laser_mm(codes, self.m.laser)
        return np.array([np.interp(tt, t, r[:, k]) for k in range(3)])
