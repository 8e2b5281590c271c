"""What a maneuver takes on DUNE beyond distance / speed, planned into the steps.

Measured on the real DUNE (docs/dune.md) and read from its maneuver source:

- After a transit longer than `POPUP_AFTER_M` the IMC export surfaces the vehicle for a GPS fix
  (a `PopUp` at the move's end) unless the vehicle's next action is a communicate (it surfaces
  for that anyway) or there is none. The export asks DUNE to keep station at the surface for
  `POPUP_SURFACE_S` (its navigation takes GPS fixes meanwhile) and go down again; ascent from and
  descent to the transit depth come on top. The decoder adds `POPUP_S` to such a move (and its
  propulsion energy: the vehicle keeps station at the surface).
- DUNE's Loiter counts its duration only once the vehicle is on the loiter circle; the run out
  from the centre (where the move left it, about 5 m short) to the circle and the join take
  about (radius + 2 m) / speed: +17 s at 1 m/s on a 15 m circle, measured. The decoder adds it
  to the sample step, so the step is the run-out plus the task's time on the circle.
- DUNE counts a waypoint reached when the time to go is `ARRIVAL_S` (its "Time Of Arrival
  Factor", 5 s; Control/PathController) and steers for the next one from there: a Goto ends
  5 s short, a FollowPath cuts each bend by 5 s and pays the turn, about `CORNER_TURN_M` more
  of path (a fin-steered LAUV turns on a radius, not in a time). A leg shorter than the arrival
  distance (a lawnmower's step between rows closer than 5 m at 1 m/s) is reached as soon as it
  is asked for: the two bends around it become one reversal, `U_TURN_M`. Measured at 1 m/s,
  turns of 30-150 degrees: each bend -1.5 s; reversals with a 4-5 m step +4 to +5 s.
- A move out of a sample starts on the loiter circle: the export sends it as a FollowPath from
  the sample's point, so DUNE goes back to the centre first (the run-out in reverse,
  `LOITER_EXIT_M`, less the arrival), then on: +12 s at 1 m/s, measured 11.9-12.8 s (a Goto
  from wherever the circle ended would take -15 to +15 s).
- The step after a PopUp starts where the PopUp left the vehicle: 24-26 m off its point (7 m
  behind, 23 m to the right, in 7 runs: DUNE's Elevate circles as it climbs and dives) and
  turned right 20-40 degrees; coming back takes `AFTER_POPUP_S` more (measured 4-8 s for a
  loiter, 5-7 s for a survey: the speed overshoot below gives most of it back).
- The contract lets no move or survey last less than its path at the vehicle's speed; where
  DUNE would fly one faster (bends cut), the plan keeps the path's time and the export slows
  that maneuver (`PathTime.pace`) so DUNE takes it.

Not modelled, measured: after a PopUp DUNE's speed controller (an integral on the speed error,
limit 400 rpm) overshoots, 1.4-1.6 m/s, and gives back the 16-19 m it lost surfacing over the
next ~100 s; a survey right after one spends about as long coming back to its first point. The
constants are measured at 1 m/s, the LAUV's usual speed; at 1.5 m/s DUNE cut bends by 2-3 s each.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

POPUP_AFTER_M = 300.0
POPUP_SURFACE_S = 15.0  # PopUp.duration: at the surface, keeping station
POPUP_S = 49.0  # the whole PopUp on DUNE: ascent from 3 m, POPUP_SURFACE_S, descent (measured)
LOITER_RADIUS_M = 15.0
LOITER_JOIN_EXTRA_M = 2.0  # the turn onto the circle, beyond the radius (measured)
LOITER_JOIN_M = LOITER_RADIUS_M + LOITER_JOIN_EXTRA_M  # run out to the circle and join it
ARRIVAL_S = 5.0  # DUNE's General "Time Of Arrival Factor": a waypoint is reached this long before it
CORNER_TURN_M = 3.5  # path a bend's turn adds (fitted: -1.5 s a bend at 1 m/s = -ARRIVAL_S + 3.5 m / v)
U_TURN_M = 9.6  # path a reversal through a skipped leg adds (fitted: +4.6 s at 1 m/s)
FULL_BEND_DEG = 30.0  # bends of this much or more cost the whole turn; gentler ones a share of it
LOITER_EXIT_M = LOITER_JOIN_M  # from the circle back to the centre, and the turn (fitted: +12 s at 1 m/s)
AFTER_POPUP_S = 6.5  # a sample or survey right after a PopUp (measured: samples +4.0 to +7.8 s, surveys +5.4, +7.1)
MIN_PACE = 0.8  # the export never slows a maneuver below this share of the planned speed
POPUP_STEP_S = POPUP_S + AFTER_POPUP_S  # what a PopUp adds to a plan: its own time and the next step's
_SAME_POINT_M = 0.5


def needs_popup(path_length_m: float, next_action: str | None, after_m: float = POPUP_AFTER_M) -> bool:
    """Whether the export ends a move of this length with a PopUp (see the module's words)."""
    return next_action is not None and next_action != "communicate" and path_length_m > after_m


def loiter_join_s(speed_mps: float) -> float:
    """Seconds from a sample's start until DUNE's Loiter is on its circle and counts time."""
    return LOITER_JOIN_M / speed_mps


def loiter_exit_s(speed_mps: Any) -> Any:
    """Seconds a move out of a loiter takes beyond its path: back from the circle to the point
    (it arrives `ARRIVAL_S` early there). Works on numbers and numpy arrays."""
    return np.maximum(0.0, LOITER_EXIT_M / speed_mps - ARRIVAL_S)



@dataclass(frozen=True)
class PathTime:
    """What DUNE takes for a FollowPath: `metres` / speed + `seconds` (the arrivals it counts
    early, negative)."""

    metres: float
    seconds: float

    def at(self, speed_mps: float) -> float:
        return self.metres / speed_mps + self.seconds

    def pace(self, speed_mps: float, planned_s: float) -> float:
        """The speed at which DUNE takes `planned_s` (never above `speed_mps`)."""
        room = planned_s - self.seconds
        if self.at(speed_mps) >= planned_s - 1e-6 or room <= 0:
            return speed_mps
        return max(MIN_PACE * speed_mps, min(speed_mps, self.metres / room))


def path_time(xy: Sequence[Sequence[float]], speed_mps: float, *, from_loiter: bool = False) -> PathTime:
    """DUNE's time for a FollowPath along `xy` (local metres) at `speed_mps`; `from_loiter`: the
    vehicle starts on a loiter circle around the first point (see the module's words)."""
    pts = _distinct(xy)
    legs = [math.dist(a, b) for a, b in zip(pts, pts[1:], strict=False)]
    metres, seconds = sum(legs), 0.0
    if from_loiter:
        metres, seconds = metres + LOITER_EXIT_M, seconds - ARRIVAL_S
    bends = [_bend_deg(pts[k - 1], pts[k], pts[k + 1]) for k in range(1, len(pts) - 1)]
    share = [min(1.0, b / FULL_BEND_DEG) for b in bends]
    reach = ARRIVAL_S * speed_mps
    k = 0
    while k < len(bends):
        # leg k + 1 runs from bend k to bend k + 1: too short, DUNE is there as soon as it asks
        if (k + 1 < len(bends) and share[k] >= 1.0
                and legs[k + 1] <= reach * (1.0 - math.cos(math.radians(bends[k])))):
            metres += U_TURN_M - legs[k + 1]
            seconds -= ARRIVAL_S
            k += 2
            continue
        metres += share[k] * CORNER_TURN_M
        seconds -= share[k] * ARRIVAL_S
        k += 1
    return PathTime(metres, seconds)


def move_time(xy: Sequence[Sequence[float]], speed_mps: float, *, from_loiter: bool,
              after_popup: bool) -> PathTime:
    """A move's or a survey's path as DUNE flies it, given the step before (see the module)."""
    pt = path_time(xy, speed_mps, from_loiter=from_loiter)
    return PathTime(pt.metres, pt.seconds + (AFTER_POPUP_S if after_popup else 0.0))


def _distinct(xy: Sequence[Sequence[float]]) -> list[tuple[float, float]]:
    out: list[tuple[float, float]] = []
    for p in xy:
        q = (float(p[0]), float(p[1]))
        if not out or math.dist(out[-1], q) > _SAME_POINT_M:
            out.append(q)
    return out


def _bend_deg(a: Sequence[float], b: Sequence[float], c: Sequence[float]) -> float:
    h1 = math.atan2(b[1] - a[1], b[0] - a[0])
    h2 = math.atan2(c[1] - b[1], c[0] - b[0])
    return abs(math.degrees(math.atan2(math.sin(h2 - h1), math.cos(h2 - h1))))
