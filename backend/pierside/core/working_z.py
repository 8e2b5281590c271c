"""Where a payload works on a vehicle: at its altitude above the bottom, or at a depth.

A payload with a catalogue `altitude_m` (sidescan, multibeam, edgetech, camera) works at that
altitude on a vehicle with an altimeter. DUNE refuses altitude control without one (the plan
aborts: "Attitude: no valid altitude measurements"), so a vehicle with `altimeter: false` does
the same work at `NO_ALTIMETER_DEPTH_M` instead, the transit depth: without a bottom distance
nothing deeper is known to be safe. The plan says so in its `notes`.

Even with an altimeter, where the water is shallower than the altitude DUNE brings the vehicle to
the surface and goes on there ("water column not deep enough for altitude control": DUNE's
Control.AUV.Attitude warns when altitude + depth is less than the altitude asked). With the
mission's soundings (contract v1.2) Pierside knows where: `step_z` reads the least water along a
step's path, and a step whose water is shallower than its altitude plus ALTITUDE_MARGIN_M works
at a depth instead, BOTTOM_CLEARANCE_M above the shallowest bottom (and a transit no deeper than
that either); the plan's notes name each such step. Without soundings the notes say that Pierside
cannot tell.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
import shapely
from shapely.geometry import LineString

from ..models.mission import Mission, Vehicle
from ..models.plan import PlanStep
from .chart import Chart
from .geo import LocalFrame

TRANSIT_DEPTH_M = 3.0
NO_ALTIMETER_DEPTH_M = TRANSIT_DEPTH_M
ALTITUDE_MARGIN_M = 0.5  # an altitude is held only in water at least this much deeper than it
BOTTOM_CLEARANCE_M = 1.0  # a step at a depth keeps this much water under the vehicle
MIN_WORK_DEPTH_M = 0.5  # and is never shallower than this (the surface is for PopUps)
SAMPLE_EVERY_M = 5.0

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


def working_z_notes(mission: Mission, steps: list[PlanStep],
                    chart: tuple[Chart, LocalFrame] | None | bool = True) -> list[str]:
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
    if chart is True:  # not handed in: read from the mission (the planner hands in its compiled one)
        chart = mission_chart(mission)
    if chart is not None:
        for s in steps:
            if s.action not in ("survey", "sample") or s.task is None or s.vehicle not in at_altitude:
                continue
            task, veh = mission.task(s.task), mission.vehicle(s.vehicle)
            alt = payload_altitude(mission, task.payload)
            water = least_water(chart, s.path or [mission.task(s.task).point])  # type: ignore[union-attr]
            if alt is None or water is None or water >= alt + ALTITUDE_MARGIN_M:
                continue
            z, _ = step_z(mission, veh, task.payload, water)
            notes.append(f"{task.id}: the water under {veh.id} is {water:.1f} m at the least, too shallow for "
                         f"{task.payload} at {alt:g} m altitude: it works at {z:.1f} m depth instead")
        return notes
    for vid, alt in at_altitude.items():
        notes.append(f"{vid} works at {alt:g} m altitude or more: where the water is shallower, DUNE "
                     f"brings it to the surface and goes on there (\"water column not deep enough for "
                     f"altitude control\"); the mission has no depth data to tell where")
    return notes


def mission_chart(mission: Mission) -> tuple[Chart, LocalFrame] | None:
    """The mission's chart where it knows depth (what `step_z` reads), else None."""
    if not (mission.depth and mission.depth.soundings):
        return None
    frame = LocalFrame.around(v.depot for v in mission.vehicles)
    chart = Chart.of(mission, frame)
    return (chart, frame) if chart.knows_depth else None


def least_water(chart: tuple[Chart, LocalFrame] | None, path: Sequence[Sequence[float]]) -> float | None:
    """The least known depth along a [lon, lat] path (every 5 m), None where none is known."""
    if chart is None or not path:
        return None
    ch, frame = chart
    xy = [frame.to_xy(p) for p in path]
    if len(xy) == 1:
        pts = np.asarray(xy)
    else:
        line = LineString(xy)
        n = max(2, int(line.length / SAMPLE_EVERY_M) + 1)
        pts = shapely.get_coordinates(shapely.line_interpolate_point(line, np.linspace(0.0, line.length, n)))
    depth = ch.depth_at(pts)
    return float(np.nanmin(depth)) if np.isfinite(depth).any() else None


def step_z(mission: Mission, vehicle: Vehicle, payload: str | None, water: float | None,
           transit: bool = False) -> tuple[float, ZUnits]:
    """(z, units) for a step with `water` metres at the least under its path (None: unknown)."""
    z, zu = (TRANSIT_DEPTH_M, "DEPTH") if transit else working_z(mission, vehicle, payload)
    if water is None:
        return z, zu
    if zu == "ALTITUDE" and water >= z + ALTITUDE_MARGIN_M:
        return z, zu
    return min(TRANSIT_DEPTH_M if zu == "ALTITUDE" else z, max(MIN_WORK_DEPTH_M, water - BOTTOM_CLEARANCE_M)), "DEPTH"
