"""Where a payload works on a vehicle: at its altitude above the bottom, or at a depth.

A payload with a catalogue `altitude_m` (sidescan, multibeam, edgetech, camera) works at that
altitude on a vehicle with an altimeter. DUNE refuses altitude control without one (the plan
aborts: "Attitude: no valid altitude measurements"), so a vehicle with `altimeter: false` does
the same work at `NO_ALTIMETER_DEPTH_M` instead, the transit depth: without a bottom distance
nothing deeper is known to be safe. The plan says so in its `notes`.

Even with an altimeter, where the water is shallower than the altitude DUNE brings the vehicle to
the surface and goes on there ("water column not deep enough for altitude control"); the plan's
notes say so for every vehicle that works at an altitude. Pierside has no bathymetry to know where.
"""

from __future__ import annotations

from typing import Literal

from ..models.mission import Mission, Vehicle
from ..models.plan import PlanStep

TRANSIT_DEPTH_M = 3.0
NO_ALTIMETER_DEPTH_M = TRANSIT_DEPTH_M

ZUnits = Literal["DEPTH", "ALTITUDE"]


def payload_altitude(mission: Mission, payload: str | None) -> float | None:
    """The payload's working altitude from the catalogue, None for one that works at a depth."""
    if payload is None:
        return None
    spec = mission.catalogue().get(payload)
    return None if spec is None or spec.altitude_m is None else float(spec.altitude_m)


def working_z(mission: Mission, vehicle: Vehicle, payload: str | None) -> tuple[float, ZUnits]:
    """(z, units) the vehicle uses for the payload: its altitude if the vehicle can hold one."""
    alt = payload_altitude(mission, payload)
    if alt is not None and vehicle.altimeter:
        return alt, "ALTITUDE"
    if alt is not None:
        return NO_ALTIMETER_DEPTH_M, "DEPTH"
    return TRANSIT_DEPTH_M, "DEPTH"


def working_z_notes(mission: Mission, steps: list[PlanStep]) -> list[str]:
    """The plan's words about working depths: a vehicle without an altimeter that works at a
    depth instead of its payload's altitude, and shallow water under an altitude."""
    notes: list[str] = []
    at_altitude: dict[str, float] = {}
    for s in steps:
        if s.action not in ("survey", "sample") or s.task is None:
            continue
        try:
            task, veh = mission.task(s.task), mission.vehicle(s.vehicle)
        except KeyError:
            continue
        alt = payload_altitude(mission, task.payload)
        if alt is None:
            continue
        what = "survey" if s.action == "survey" else "sample"
        if not veh.altimeter:
            notes.append(f"{veh.id} has no altimeter: its {task.payload} {what} of {task.id} runs at "
                         f"{NO_ALTIMETER_DEPTH_M:g} m depth instead of {alt:g} m altitude")
        else:
            at_altitude[veh.id] = min(alt, at_altitude.get(veh.id, alt))
    for vid, alt in at_altitude.items():
        notes.append(f"{vid} works at {alt:g} m altitude or more: where the water is shallower, DUNE "
                     f"brings it to the surface and goes on there (\"water column not deep enough for "
                     f"altitude control\")")
    return notes
