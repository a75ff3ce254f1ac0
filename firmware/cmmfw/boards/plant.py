# The simulated machine under the sim board: the only physics below the host.
#
# Written on purpose without the host's kinematics, so that each checks the other: its own
# Newton on the cosine-rule equations for the leg lengths and its own trilateration.
# Motors: step counts -> carriage height with scale error, backlash and a smooth position
# error; lasers: true leg lengths -> raw 14-bit codes with noise, resolution, linearity,
# pipeline lag, range limits and error codes; probe: contact with workpieces after
# pre-travel, with its overtravel limit; temperature: a drifting air temperature that expands the
# legs' fixed parts (the dead distances) and the workpieces, read by sensors with their own errors.

import math
from array import array

ERROR_CODE = 16371  # ILD 13xx: no valid target (out of range)
CODE_SPAN = 16368  # ILD 13xx: codes over 102 % of the range, from 1 % below its start
REST_TICKS = 20  # ticks without a step after which a motor's next step starts a new move
REPEAT_RAMP_MM = 1.0
NORMAL_BITS = 12  # the lasers' noise: draws from a table of 4096 standard normal deviates


def sub(a, b):
    return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]


def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def scale(a, k):
    return [a[0] * k, a[1] * k, a[2] * k]


def add(a, b):
    return [a[0] + b[0], a[1] + b[1], a[2] + b[2]]


def unit(a):
    return scale(a, 1.0 / math.sqrt(dot(a, a)))


class Noise:
    """xorshift32 and Box–Muller: MicroPython's random has no gauss() and no generator objects.

    ``normal()``, for the lasers' 2250 draws a second of board time: a table entry at a random index.
    Box–Muller allocated 14 floats a draw on the unix port (32 B each), most of the twin's garbage
    and a quarter of an idle 10x board's core in collections; the table's deviates are made by it
    once, then shifted and scaled to mean 0 and variance 1 exactly (its tails end near 3.5 σ)."""

    def __init__(self, seed):
        self.x = (seed * 2654435761) & 0xFFFFFFFF or 1
        n = 1 << NORMAL_BITS
        t = self.table = array("f", bytes(4 * n))  # one block first: a list grown by 4096 floats fragments
        for k in range(n):
            t[k] = self.gauss(0.0, 1.0)
        mean = sum(t) / n
        rms = math.sqrt(sum((v - mean) * (v - mean) for v in t) / n)
        for k in range(n):
            t[k] = (t[k] - mean) / rms

    def step(self):
        """The next 32-bit state (an int: no allocation)."""
        x = self.x
        x ^= (x << 13) & 0xFFFFFFFF
        x ^= x >> 17
        x ^= (x << 5) & 0xFFFFFFFF
        self.x = x
        return x

    def normal(self):
        """A standard normal deviate from the table."""
        return self.table[self.step() >> (32 - NORMAL_BITS)]

    def uniform(self):
        return (self.step() + 0.5) / 4294967296.0

    def gauss(self, mu, sigma):
        return mu + sigma * math.sqrt(-2.0 * math.log(self.uniform())) * math.cos(2 * math.pi * self.uniform())


class Workpiece:
    """Signed clearance (mm) of the stylus ball centre from the surface, minus the ball radius."""

    def __init__(self, spec):
        self.kind = spec["kind"]
        self.spec = self.cold = spec

    def expand(self, k):
        """Every size times ``k`` about the workpiece's own centre (a sphere's, a bore's axis, a block's
        centre); a plane and a cone (about its apex) are unchanged by a uniform expansion."""
        c = self.cold
        s = dict(c)
        if self.kind in ("sphere", "ring"):
            s["radius"] = c["radius"] * k
            if "outer" in c:
                s["outer"] = c["outer"] * k
        elif self.kind == "block":
            mid = [0.5 * (c["lo"][i] + c["hi"][i]) for i in range(3)]
            s["lo"] = [mid[i] + (c["lo"][i] - mid[i]) * k for i in range(3)]
            s["hi"] = [mid[i] + (c["hi"][i] - mid[i]) * k for i in range(3)]
        self.spec = s

    def clearance(self, P, ball_r):
        s = self.spec
        if self.kind == "sphere":
            return math.sqrt(dot(sub(P, s["centre"]), sub(P, s["centre"]))) - s["radius"] - ball_r
        if self.kind == "plane":
            return dot(sub(P, s["point"]), unit(s["normal"])) - ball_r
        if self.kind == "block":  # box [lo, hi] turned about its centre: by "turn_deg" about the vertical,
            lo, hi = s["lo"], s["hi"]  # or to its own "axes" (x, y, z unit rows in machine coordinates)
            if "turn_deg" in s:  # the point in the box's own axes
                a = -math.radians(s["turn_deg"])
                cx, cy = 0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])
                dx, dy = P[0] - cx, P[1] - cy
                P = [cx + math.cos(a) * dx - math.sin(a) * dy, cy + math.sin(a) * dx + math.cos(a) * dy, P[2]]
            elif "axes" in s:
                A, mid = s["axes"], [0.5 * (lo[k] + hi[k]) for k in range(3)]
                d = sub(P, mid)
                P = [mid[k] + dot(A[3 * k:3 * k + 3], d) for k in range(3)]
            d = [max(lo[k] - P[k], 0.0, P[k] - hi[k]) for k in range(3)]
            outside = math.sqrt(dot(d, d))
            if outside > 0:
                return outside - ball_r
            return -min(min(P[k] - lo[k], hi[k] - P[k]) for k in range(3)) - ball_r
        if self.kind == "ring":  # a bore, vertical axis, between z0 and z1 (a gauge of outer radius "outer")
            c = s["centre"]
            if not s["z0"] <= P[2] <= s["z1"]:
                return 1e9
            r = math.sqrt((P[0] - c[0]) ** 2 + (P[1] - c[1]) ** 2)
            if "outer" in s and r > 0.5 * (s["radius"] + s["outer"]):  # nearer the ring's outside
                return r - s["outer"] - ball_r
            return s["radius"] - r - ball_r
        if self.kind == "cone":  # solid cone from its apex along the unit axis, cut at t0 <= t <= t1 (mm)
            d = unit(s["axis"])
            v = sub(P, s["apex"])
            t = dot(v, d)
            w = sub(v, scale(d, t))
            rho = math.sqrt(dot(w, w))
            c, sn = math.cos(s["half_angle"]), math.sin(s["half_angle"])
            side = rho * c - t * sn if t * c + rho * sn >= 0 else math.sqrt(t * t + rho * rho)
            # the solid is the intersection: its distance is at least each part's, and equal on the side
            return max(side, s["t0"] - t, t - s["t1"]) - ball_r
        raise ValueError("unknown workpiece kind %s" % self.kind)


class Plant:
    def __init__(self, cfg, seed=1):
        m = cfg["machine"]
        self.origin, self.slope = m["origin"], m["slope"]
        self.cos_beta = [math.cos(b) for b in m["beta"]]
        self.dead = m["dead_distance"]
        self.home, self.microstep = m["home"], m["microstep"]
        self.motor_scale = m.get("motor_scale", [1.0, 1.0, 1.0])
        # where each home sensor switches, above the home height (mm): once homed, the pivot stands there
        self.motor_offset = m.get("motor_offset", [0.0, 0.0, 0.0])
        self.backlash = m.get("backlash", [0.0, 0.0, 0.0])
        # a true machine file's stage maps (mm): map2 u^2 + map3 u^3 of each carriage's place over the
        # travel, u = (reading - home) / half_travel - 1, as the host's reading model states them
        self.motor_map = m.get("motor_map", [[0.0] * 3, [0.0] * 3])
        self.map_half_travel = m.get("map_half_travel", 150.0)
        self.position_error = m.get("position_error", [0.0, 0.0, 0.0])  # amplitude, mm, over the travel
        # where the carriages stand at power-up, above home (mm): step counts start at 0 there and mean
        # nothing absolute until homing finds the home sensor
        self.power_up = list(m.get("power_up", [0.0, 0.0, 0.0]))
        self.dead_sensors = list(m.get("dead_home_sensors", []))  # axes whose home sensor never switches
        # spherical-joint run-out (mm): the pivot centre wanders with the joint's angle, repeatably
        self.runout = m.get("runout", [0.0, 0.0, 0.0])
        las = cfg["laser"]
        self.range, self.noise = las["range"], las["noise"]
        # the reading model's laser scale and offset (leg = dead + offset + scale * reading), per laser
        self.laser_scale, self.laser_offset = las.get("scale", [1.0] * 3), las.get("offset", [0.0] * 3)
        self.laser_map = las.get("map", [[0.0] * 3, [0.0] * 3])  # the same for each laser, v over its range
        self.map_half_range = las.get("map_half_range", 50.0)
        lin = las["linearity"]  # amplitude (mm) of one sine period over the range, per laser, with its phase
        self.lin = lin if isinstance(lin, list) else [lin] * 3
        self.lin_phase = las.get("linearity_phase", [0.0, 0.0, 0.0])
        # the code's scale (codes per mm) and offset, once: every float operation on the unix port
        # allocates (32 B), and the lasers' frames were most of the twin's garbage (3 kB a frame)
        self.code_per_mm = CODE_SPAN / (1.02 * self.range)
        self.code_at_zero = 0.01 * CODE_SPAN / 1.02 + 0.5
        self.lin_k = 2 * math.pi / self.range
        self.code_max = self.range * self.code_per_mm + self.code_at_zero  # the range's end, in codes
        self.noise_codes = self.noise * self.code_per_mm
        # repeatability: σ (mm) of where a carriage stops, a new error drawn as each move starts and
        # reached over its first REPEAT_RAMP_MM (a jump at the start of a retract would touch again)
        self.repeatability = m.get("repeatability", 0.0)
        self.stop_error = [0.0, 0.0, 0.0]
        self.stop_from, self.stop_to, self.moved_mm, self.idle = [0.0] * 3, [0.0] * 3, [0.0] * 3, [REST_TICKS] * 3
        self.lag = las["lag_frames"]
        p = cfg["probe"]
        self.ball_r, self.pretravel, self.overtravel = p["ball_diameter"] / 2, p["pretravel"], p["overtravel"]
        self.fixed = [Workpiece(w) for w in cfg.get("workpieces", [])]
        # an artefact the operator moves between positions (an ISO 10360-2 step gauge): its
        # workpieces at each position, on the table beside the fixed ones once placed
        self.placements = cfg.get("placements", [])
        self.workpieces = self.fixed
        th = cfg.get("thermal") or {}
        # air temperature (°C) at board time t (s): start + rate · t; the legs' fixed parts (dead
        # distances, given at 20 °C) and the workpieces expand with it
        self.thermal = th
        self.dead20 = list(self.dead)
        self.T = None if th else 20.0
        self.rng = Noise(seed)
        self.steps = [0, 0, 0]
        self.last_dir = [1, 1, 1]
        self.l = None
        self.history = []  # true leg lengths at the last laser frames: the sensors' pipeline lag
        self.warm(0.0)
        self.code_lines()
        self.update()

    # temperature ------------------------------------------------------------
    def warm(self, t_s):
        """The temperature at board time ``t_s`` (s), and what it does to the legs and the workpieces."""
        th = self.thermal
        if not th:
            return
        T = th.get("start_C", 20.0) + th.get("rate_K_per_s", 0.0) * t_s
        if T == self.T:
            return
        self.T = T
        a = th.get("leg_cte_per_K", 0.0)
        self.dead = [d * (1.0 + a * (T - 20.0)) for d in self.dead20]
        self.code_lines()  # the dead distances moved the codes
        k = 1.0 + th.get("part_cte_per_K", 0.0) * (T - 20.0)
        for w in self.workpieces:
            w.expand(k)

    def place_artefact(self, k):
        """The artefact at its ``k``-th position (< 0: off the table), at the temperature now."""
        placed = [Workpiece(w) for w in self.placements[k]] if k >= 0 else []
        self.workpieces = self.fixed + placed
        if self.thermal:
            k = 1.0 + self.thermal.get("part_cte_per_K", 0.0) * (self.T - 20.0)
            for w in placed:
                w.expand(k)

    def sensors(self):
        """What the temperature sensors read (°C): the temperature, each sensor's offset, its noise."""
        out = []
        for s in self.thermal.get("sensors", []):
            out.append(self.T + s.get("offset_K", 0.0) + self.rng.gauss(0.0, s.get("noise_K", 0.0)))
        return out

    # motors -----------------------------------------------------------------
    def base(self, axis):
        """Where the carriage's count puts it (mm): home, power-up place and scale error; the height its
        home sensor switches on (as the reading model's offset means it)."""
        return self.home + self.power_up[axis] + self.steps[axis] * self.microstep * self.motor_scale[axis]

    def carriage(self, axis):
        """True pivot height (mm) from the step count: scale error, map, backlash, position error."""
        z = self.base(axis)
        # the map follows the carriage's place, not its count (which means nothing before homing): the
        # reading it would have once homed
        u = (z - self.home - self.motor_offset[axis]) / self.motor_scale[axis] / self.map_half_travel - 1.0
        z += self.motor_map[0][axis] * u * u + self.motor_map[1][axis] * u * u * u
        z -= self.last_dir[axis] * self.backlash[axis] / 2
        return z + self.position_error[axis] * math.sin((z - self.home) / 300.0 * math.pi) + self.stop_error[axis]

    def at_home(self, axis):
        """The magnetic home sensor: the carriage at or below its switching height."""
        switch = self.home + self.motor_offset[axis]
        return axis not in self.dead_sensors and self.base(axis) + self.stop_error[axis] <= switch

    def zero(self, axis):
        """Homing found the sensor: the carriage is at home, its step count becomes 0."""
        self.rebase(axis, 0)

    def rebase(self, axis, steps):
        """Motor ``axis``'s count becomes ``steps`` where it stands (the carriage does not move)."""
        self.power_up[axis] += (self.steps[axis] - steps) * self.microstep * self.motor_scale[axis]
        self.steps[axis] = steps
        self.update()

    def move(self, targets):
        for axis in range(3):
            d = targets[axis] - self.steps[axis]
            if d:
                self.last_dir[axis] = 1 if d > 0 else -1
                self.steps[axis] = targets[axis]
                if self.repeatability:
                    self.repeat(axis, abs(d) * self.microstep)
            else:
                self.idle[axis] += 1
        self.update()

    def repeat(self, axis, step_mm):
        """The carriage's repeatability error as it moves ``step_mm`` further in this move."""
        if self.idle[axis] >= REST_TICKS:  # it stood still: a new move, a new error to stop with
            self.stop_from[axis], self.stop_to[axis] = self.stop_error[axis], self.rng.gauss(0.0, self.repeatability)
            self.moved_mm[axis] = 0.0
        self.idle[axis] = 0
        self.moved_mm[axis] += step_mm
        f = min(self.moved_mm[axis] / REPEAT_RAMP_MM, 1.0)
        self.stop_error[axis] = self.stop_from[axis] + (self.stop_to[axis] - self.stop_from[axis]) * f

    def place(self, steps):
        """The machine as it was at these step counts on the way of the last move (the motors'
        directions kept): where a tick's probe trigger happened."""
        self.steps = list(steps)
        self.update()

    # the rigid tetrahedron ---------------------------------------------------
    def pivots(self):
        out = []
        for i in range(3):
            z = self.carriage(i)
            o, s = self.origin[i], self.slope[i]
            p = [o[0] + s[0] * z, o[1] + s[1] * z, z]
            if self.runout[i] and self.l is not None and hasattr(self, "P"):
                u = unit(sub(p, self.P))  # the leg's direction: the joint's orientation
                a = self.runout[i]
                p = [p[0] + a * math.sin(7 * u[0]), p[1] + a * math.sin(7 * u[1]), p[2] + a * math.cos(5 * u[0])]
            out.append(p)
        return out

    def legs(self, p):
        """Leg lengths by Newton on |p_i - p_j|^2 = l_i^2 + l_j^2 - 2 l_i l_j cos b_ij, warm-started."""
        D2 = [dot(sub(p[i], p[(i + 1) % 3]), sub(p[i], p[(i + 1) % 3])) for i in range(3)]
        c = self.cos_beta
        l = list(self.l) if self.l else [math.sqrt(sum(D2) / 3 / (2 - 2 * c[0]))] * 3
        for _ in range(50):
            f = [l[i] ** 2 + l[(i + 1) % 3] ** 2 - 2 * l[i] * l[(i + 1) % 3] * c[i] - D2[i] for i in range(3)]
            a = [2 * (l[i] - l[(i + 1) % 3] * c[i]) for i in range(3)]
            b = [2 * (l[(i + 1) % 3] - l[i] * c[i]) for i in range(3)]
            # J = [[a0, b0, 0], [0, a1, b1], [b2, 0, a2]]: eliminate by hand
            det = a[0] * a[1] * a[2] + b[0] * b[1] * b[2]
            d0 = (f[0] * a[1] * a[2] - b[0] * (f[1] * a[2] - b[1] * f[2])) / det
            d1 = (f[1] - b[1] * ((f[2] - b[2] * d0) / a[2])) / a[1]
            d2 = (f[2] - b[2] * d0) / a[2]
            l = [l[0] - d0, l[1] - d1, l[2] - d2]
            if max(abs(d0), abs(d1), abs(d2)) < 1e-11:
                break
        return l

    def tip(self, p, l):
        """The vertex below the pivots: intersection of three spheres by vector algebra."""
        n = cross(sub(p[1], p[0]), sub(p[2], p[0]))
        if n[2] > 0:
            n = scale(n, -1.0)
        # the point of the pivot plane equidistant in the power sense, then down along n
        nn = dot(n, n)
        k = [dot(p[i], p[i]) - l[i] ** 2 for i in range(3)]
        # solve 2 (p1-p0).x = k1-k0, 2 (p2-p0).x = k2-k0, n.x = n.p0 for the foot point x
        r1, r2 = scale(sub(p[1], p[0]), 2.0), scale(sub(p[2], p[0]), 2.0)
        rhs = [k[1] - k[0], k[2] - k[0], dot(n, p[0])]
        rows = [r1, r2, n]
        det = dot(rows[0], cross(rows[1], rows[2]))
        x = scale(add(add(scale(cross(rows[1], rows[2]), rhs[0]), scale(cross(rows[2], rows[0]), rhs[1])),
                      scale(cross(rows[0], rows[1]), rhs[2])), 1.0 / det)
        h2 = l[0] ** 2 - dot(sub(x, p[0]), sub(x, p[0]))
        return add(x, scale(n, math.sqrt(max(h2, 0.0)) / math.sqrt(nn)))

    def update(self):
        p = self.pivots()
        self.l = self.legs(p)
        self.P = self.tip(p, self.l)
        self.p = p

    # lasers -----------------------------------------------------------------
    def laser_codes(self, legs=None):
        """Raw codes of the three lasers for one frame, from the lengths `lag` frames ago; this
        frame's lengths are ``legs`` (mm) where given (a frame inside a tick), else the legs now."""
        self.history.append(list(self.l) if legs is None else legs)
        if len(self.history) > self.lag + 1:
            self.history.pop(0)
        l = self.history[0]
        return [self.code(i, l[i]) for i in range(3)]

    def code_lines(self):
        """Each laser's code as a straight line in the leg's length (codes, codes per mm), or None where
        its map or linearity bends it: five float operations a code instead of thirty."""
        self.lines = []
        for i in range(3):
            if self.laser_map[0][i] or self.laser_map[1][i] or self.lin[i]:
                self.lines.append(None)
            else:
                gain = self.code_per_mm / self.laser_scale[i]
                self.lines.append((self.code_at_zero - (self.dead[i] + self.laser_offset[i]) * gain, gain))

    def code(self, i, length):
        """The raw code laser ``i`` reads for leg length ``length`` (mm): its dead distance, linearity,
        noise, range and resolution; the error code outside its range."""
        line = self.lines[i]
        if line is not None:
            c = line[0] + length * line[1] + self.noise_codes * self.rng.normal()
            return int(c) if self.code_at_zero <= c <= self.code_max else ERROR_CODE
        r = (length - self.dead[i] - self.laser_offset[i]) / self.laser_scale[i]
        m2, m3 = self.laser_map[0][i], self.laser_map[1][i]
        if m2 or m3:  # the map's inverse by a fixed point (its slope is small: two digits a pass)
            r0 = r
            for _ in range(20):
                v = r / self.map_half_range - 1.0
                last, r = r, r0 - (m2 * v * v + m3 * v * v * v) / self.laser_scale[i]
                if abs(r - last) < 1e-12:
                    break
        if self.lin[i]:
            r += self.lin[i] * math.sin(self.lin_k * r + self.lin_phase[i])
        r += self.noise * self.rng.normal()  # drawn even when 0: the noise's sequence stays the seed's
        if not 0.0 <= r <= self.range:
            return ERROR_CODE
        return int(r * self.code_per_mm + self.code_at_zero)

    # probe --------------------------------------------------------------------
    def penetration(self):
        """How far (mm) the ball is past first contact with the nearest workpiece (< 0: clear)."""
        best = -1e9
        for w in self.workpieces:
            best = max(best, -w.clearance(self.P, self.ball_r))
        return best

    def truth(self):
        """What the plant is now, for tests: tip, legs, pivots (mm), steps, penetration (mm), °C."""
        return {"tip": self.P, "legs": self.l, "pivots": self.p, "steps": self.steps, "penetration": self.penetration(),
                "temperature_C": self.T}

    def triggered(self):
        return self.penetration() >= self.pretravel
