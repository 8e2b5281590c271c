"""The sea the simulated fleet sails in: currents, bottom, and what DUNE does that the plan ignores.

Deterministic given a seed: the field's shape (eddy positions, tidal phase, bumps of the bottom)
comes from the seed alone, and the sea state only scales it, so `calm` and `rough` with one seed
are the same sea with weaker or stronger currents. Coordinates are metres east/north of the
mission frame's origin (the centre of the depots, `core.geo.LocalFrame`); times are seconds from
dispatch.

- Current field = a tidal mean (M2, 12.42 h, rotating sign along a seeded axis, plus a small
  residual drift) + a few smooth Gaussian eddies (divergence-free, peak speed at their radius)
  + offshore strengthening (currents grow away from the pier); scaled by the sea state. Each
  maneuver also gets a small constant "gust" (unresolved turbulence) drawn from the vehicle's
  random stream.
- Bathymetry: about 8 m at the depots, deeper offshore (a smooth slope, steeper along a seeded
  offshore bearing) with smooth bumps (banks and holes of a few metres), never shallower than 3 m.
- Time to reach depth: vertical rates of an LAUV diving/climbing in place (0.4 m/s down,
  0.5 m/s up): working at a few metres above a deeper bottom takes longer to reach.
- Survey turns: extra seconds per radian of heading change at a survey's corners (overshoot and
  line re-acquisition), more in a rougher sea.
- GPS surfacing after long transits (PopUp): time at the surface to get a fix, longer when waves
  wash over the antenna.
- Energy cost of currents: extra propulsion while moving (control effort against the current)
  and while holding a station (driving back against the drift).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

import numpy as np

SEA_STATES = ("calm", "realistic", "rough")
M2_PERIOD_S = 44_712.0


@dataclass(frozen=True)
class SeaParams:
    tide_mps: float  # amplitude of the tidal current
    eddy_mps: float  # peak speed of the strongest eddy
    offshore_gain_per_km: float  # currents grow by this fraction per km offshore
    gust_mps: float  # per-maneuver random current (standard deviation per component)
    gps_fix_s: tuple[float, float]  # time at the surface to get a fix, (shortest, longest)
    turn_s_per_rad: float  # survey: extra seconds per radian of turn
    jitter_s: float  # timed actions (sample, communicate): scale of their end's lateness
    descent_mps: float = 0.4
    ascent_mps: float = 0.5


PARAMS: dict[str, SeaParams] = {
    "calm": SeaParams(tide_mps=0.03, eddy_mps=0.02, offshore_gain_per_km=0.1, gust_mps=0.005,
                      gps_fix_s=(6.0, 18.0), turn_s_per_rad=1.5, jitter_s=0.1),
    "realistic": SeaParams(tide_mps=0.14, eddy_mps=0.10, offshore_gain_per_km=0.2, gust_mps=0.02,
                           gps_fix_s=(12.0, 60.0), turn_s_per_rad=4.0, jitter_s=0.25),
    "rough": SeaParams(tide_mps=0.32, eddy_mps=0.24, offshore_gain_per_km=0.3, gust_mps=0.05,
                       gps_fix_s=(25.0, 140.0), turn_s_per_rad=9.0, jitter_s=0.8),
}

N_EDDIES = 5
N_BUMPS = 10
MIN_DEPTH_M = 3.0


class Sea:
    def __init__(self, state: str = "realistic", seed: int = 0) -> None:
        if state not in PARAMS:
            raise ValueError(f"sea must be one of {', '.join(SEA_STATES)}, not {state!r}")
        self.state = state
        self.seed = int(seed)
        self.p = PARAMS[state]
        rng = np.random.default_rng([self.seed, 20150505])
        # tide: along a seeded axis, sign alternating with the M2 period
        a = rng.uniform(0, 2 * math.pi)
        self._tide_axis = (math.cos(a), math.sin(a))
        self._tide_phase = float(rng.uniform(0, 2 * math.pi))
        r = rng.uniform(0, 2 * math.pi)
        self._residual = (0.25 * math.cos(r), 0.25 * math.sin(r))  # fraction of the tide amplitude
        self._omega = 2 * math.pi / M2_PERIOD_S
        # eddies: (x, y, radius, signed peak speed as a fraction of eddy_mps)
        self._eddies = [
            (float(rng.uniform(-3000, 3000)), float(rng.uniform(-3000, 3000)), float(rng.uniform(300, 1200)),
             float(rng.choice((-1.0, 1.0)) * rng.uniform(0.4, 1.0)))
            for _ in range(N_EDDIES)
        ]
        # bathymetry: an offshore bearing, a slope, bumps (x, y, sigma, amplitude)
        o = rng.uniform(0, 2 * math.pi)
        self._offshore = (math.cos(o), math.sin(o))
        self._slope_per_m = float(rng.uniform(0.004, 0.008))
        self._bumps = [
            (float(rng.uniform(-2500, 2500)), float(rng.uniform(-2500, 2500)), float(rng.uniform(80, 400)),
             float(rng.choice((-1.0, 1.0)) * rng.uniform(1.5, 5.0)))
            for _ in range(N_BUMPS)
        ]

    # -- currents -------------------------------------------------------------------------------
    def current(self, x: float, y: float, t: float) -> tuple[float, float]:
        """Current (east, north) in m/s at (x, y) metres and t seconds. Scalar: the simulator's hot path."""
        p = self.p
        tide = p.tide_mps * math.cos(self._omega * t + self._tide_phase)
        u = tide * self._tide_axis[0] + p.tide_mps * self._residual[0]
        v = tide * self._tide_axis[1] + p.tide_mps * self._residual[1]
        em = p.eddy_mps
        for ex, ey, er, es in self._eddies:
            dx, dy = x - ex, y - ey
            q = (dx * dx + dy * dy) / (er * er)
            if q < 25.0:
                k = em * es * math.exp(0.5 * (1.0 - q)) / er
                u -= k * dy
                v += k * dx
        s = x * self._offshore[0] + y * self._offshore[1]
        g = 1.0 + p.offshore_gain_per_km * s / 1000.0
        g = 0.5 if g < 0.5 else (2.0 if g > 2.0 else g)
        return (u * g, v * g)

    def current_grid(self, xs: np.ndarray, ys: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised `current` (for maps and tests)."""
        p = self.p
        tide = p.tide_mps * math.cos(self._omega * t + self._tide_phase)
        u = np.full(np.shape(xs), tide * self._tide_axis[0] + p.tide_mps * self._residual[0])
        v = np.full(np.shape(xs), tide * self._tide_axis[1] + p.tide_mps * self._residual[1])
        for ex, ey, er, es in self._eddies:
            dx, dy = xs - ex, ys - ey
            q = (dx * dx + dy * dy) / (er * er)
            k = np.where(q < 25.0, p.eddy_mps * es * np.exp(0.5 * (1.0 - q)) / er, 0.0)
            u = u - k * dy
            v = v + k * dx
        s = xs * self._offshore[0] + ys * self._offshore[1]
        g = np.clip(1.0 + p.offshore_gain_per_km * s / 1000.0, 0.5, 2.0)
        return u * g, v * g

    def gust(self, rng: random.Random) -> tuple[float, float]:
        g = self.p.gust_mps
        return (rng.gauss(0.0, g), rng.gauss(0.0, g))

    # -- the bottom -----------------------------------------------------------------------------
    def depth(self, x: float, y: float) -> float:
        """Water depth (m) at (x, y): smooth, deeper offshore, with bumps."""
        r = math.sqrt(x * x + y * y + 200.0 * 200.0) - 200.0
        s = x * self._offshore[0] + y * self._offshore[1]
        d = 8.0 + self._slope_per_m * (0.6 * r + 0.4 * s)
        for bx, by, bs, ba in self._bumps:
            dx, dy = x - bx, y - by
            q = (dx * dx + dy * dy) / (2.0 * bs * bs)
            if q < 12.0:
                d += ba * math.exp(-q)
        return d if d > MIN_DEPTH_M else MIN_DEPTH_M

    def working_depth(self, x: float, y: float, z: float, z_units: str) -> float:
        """The depth (m below the surface) of a maneuver's z: DEPTH as is, ALTITUDE above the bottom."""
        if z_units == "ALTITUDE":
            bottom = self.depth(x, y)
            return max(0.5, min(bottom - 0.5, bottom - z))
        return max(0.0, z)

    def vertical_s(self, from_depth: float, to_depth: float) -> float:
        dz = to_depth - from_depth
        return dz / self.p.descent_mps if dz > 0 else -dz / self.p.ascent_mps

    # -- what DUNE adds -----------------------------------------------------------------------
    def gps_fix_s(self, rng: random.Random) -> float:
        lo, hi = self.p.gps_fix_s
        return lo + (hi - lo) * rng.betavariate(2.0, 3.0)

    def turn_extra_s(self, angle_rad: float, rng: random.Random) -> float:
        """Extra time for a survey corner of `angle_rad` (0 = straight on, pi = U-turn)."""
        a = abs(angle_rad)
        if a < 0.05:
            return 0.0
        return a * self.p.turn_s_per_rad * (0.6 + 0.8 * rng.random())

    def timing_jitter_s(self, rng: random.Random) -> float:
        """Lateness of a timed action's end (acknowledgement, station acquisition)."""
        return abs(rng.gauss(0.0, self.p.jitter_s))

    # -- energy ---------------------------------------------------------------------------------
    @staticmethod
    def current_power_w(move_w: float, speed_mps: float, current_mps: float, *, moving: bool) -> float:
        """Extra propulsion power for a current of `current_mps` at the vehicle's cruise `speed_mps`."""
        ratio = min(1.5, current_mps / speed_mps) if speed_mps > 0 else 0.0
        return move_w * (0.5 * ratio * ratio if moving else min(1.0, ratio))
