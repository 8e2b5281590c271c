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
"""

from __future__ import annotations

POPUP_AFTER_M = 300.0
POPUP_SURFACE_S = 15.0  # PopUp.duration: at the surface, keeping station
POPUP_S = 49.0  # the whole PopUp on DUNE: ascent from 3 m, POPUP_SURFACE_S, descent (measured)
LOITER_RADIUS_M = 15.0
LOITER_JOIN_EXTRA_M = 2.0  # the turn onto the circle, beyond the radius (measured)
LOITER_JOIN_M = LOITER_RADIUS_M + LOITER_JOIN_EXTRA_M  # run out to the circle and join it


def needs_popup(path_length_m: float, next_action: str | None, after_m: float = POPUP_AFTER_M) -> bool:
    """Whether the export ends a move of this length with a PopUp (see the module's words)."""
    return next_action is not None and next_action != "communicate" and path_length_m > after_m


def loiter_join_s(speed_mps: float) -> float:
    """Seconds from a sample's start until DUNE's Loiter is on its circle and counts time."""
    return LOITER_JOIN_M / speed_mps
