"""The rule checker: does a plan obey the contract's rules for its mission?

It reads only the mission and the plan document (never an engine's internals), so it judges
every engine alike. Tolerances match the contract's reading: 1 ms on times, 2 m on places,
1 m for two names being one place, 99 % swath coverage of a survey's polygon.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import LineString, Point

from ..models.mission import Mission, SampleTask, SurveyTask, Vehicle
from ..models.plan import CheckReport, PlanDocument, PlanStep
from .chart import Chart
from .geo import LocalFrame, distance_m, path_length_m

EPS_T = 1e-3
NEAR_M = 2.0
SAME_PLACE_M = 1.0
MIN_COVERAGE = 0.99
DEPTH_STEP_M = 5.0  # the chart's depth rule is read every this many metres along a path
DEPTH_TOL_M = 0.1


def survey_coverage(frame: LocalFrame, task: SurveyTask, path: list[tuple[float, float]], swath_m: float) -> float:
    poly = frame.geom_to_xy(task.area.to_shapely())
    geom = LineString([frame.to_xy(p) for p in path]) if len(path) > 1 else Point(frame.to_xy(path[0]))
    return float(geom.buffer(swath_m / 2.0, cap_style="flat").intersection(poly).area / poly.area)


class _Checker:
    def __init__(self, mission: Mission, plan: PlanDocument) -> None:
        self.m, self.plan = mission, plan
        self.problems: list[str] = []
        self.catalogue = mission.catalogue()
        self.frame = LocalFrame.around(v.depot for v in mission.vehicles)
        chart = Chart.of(mission, self.frame) if (mission.keep_out or (mission.depth and mission.depth.soundings)) else None
        self.chart = None if chart is None or chart.empty else chart
        # the keep-out areas a path may meet, found by an R-tree (1,400 paths x 20 areas otherwise)
        self._zone_tree = shapely.STRtree([z.inner for z in self.chart.zones]) if self.chart is not None else None

    def err(self, msg: str) -> None:
        self.problems.append(msg)

    def run(self) -> list[str]:
        plan, m = self.plan, self.m
        if plan.status != "solved":
            return [f"plan status is {plan.status}, not solved"]
        vehicles = {v.id: v for v in m.vehicles}
        tasks = {t.id: t for t in m.tasks}
        if self.chart is not None:
            self._vehicles_on_chart()
        clock = {v.id: 0.0 for v in m.vehicles}
        where = {v.id: tuple(v.start) for v in m.vehicles}
        battery = {v.id: float(v.battery_wh) for v in m.vehicles}
        arrived: dict[str, tuple[str | None, float]] = {v.id: (None, 0.0) for v in m.vehicles}
        stays: dict[str, list[tuple[str, float, float]]] = defaultdict(list)
        held: dict[str, tuple[str, float]] = {}
        delivered: set[str] = set()
        surveying: dict[str, list[tuple[str, float, float]]] = defaultdict(list)
        end = 0.0
        for i, s in enumerate(sorted(plan.steps, key=lambda s: (s.start_s, s.vehicle))):
            tag = f"step {i} ({s.vehicle} {s.action} {s.task or ''})".replace(" )", ")")
            v = vehicles.get(s.vehicle)
            if v is None:
                self.err(f"{tag}: no such vehicle")
                continue
            if not v.available:
                self.err(f"{tag}: vehicle is marked unavailable")
            if s.duration_s < 0:
                self.err(f"{tag}: negative duration")
            if s.start_s < clock[v.id] - EPS_T:
                self.err(f"{tag}: overlaps the vehicle's previous action (ends {clock[v.id]:.3f} s)")
            a, b = plan.locations.get(s.from_), plan.locations.get(s.to)
            if a is None or b is None:
                self.err(f"{tag}: 'from'/'to' is not a key of locations")
                continue
            if distance_m(a, where[v.id]) > NEAR_M:
                self.err(f"{tag}: starts at {s.from_} but the vehicle is {distance_m(a, where[v.id]):.1f} m away")
            want_wh = self._energy_and_rules(tag, s, v, tasks, a, b, held, delivered, surveying)
            if want_wh is None:
                continue
            if abs(s.energy_wh - want_wh) > 1e-6 + 1e-6 * want_wh:
                self.err(f"{tag}: energy_wh {s.energy_wh:.6f} but the energy model gives {want_wh:.6f}")
            battery[v.id] -= want_wh
            if battery[v.id] < -1e-6:
                self.err(f"{tag}: battery goes to {battery[v.id]:.3f} Wh")
            if s.action in ("move", "survey"):
                place, since = arrived[v.id]
                stays[s.from_].append((v.id, since, s.start_s))
                arrived[v.id] = (s.to, s.end_s)
            clock[v.id] = s.end_s
            where[v.id] = tuple(b)
            end = max(end, s.end_s)
        for vid, (place, since) in arrived.items():
            if place is not None:
                stays[place].append((vid, since, float("inf")))
        self._collisions(stays)
        missing = sorted(set(tasks) - delivered)
        if missing:
            shown = ", ".join(missing[:10]) + (" …" if len(missing) > 10 else "")
            self.err(f"no data delivered for: {shown}")
        if plan.makespan_s is None or abs(plan.makespan_s - end) > 1.0:
            self.err(f"makespan_s is {plan.makespan_s} but the last action ends at {end:.1f} s")
        return self.problems

    def _energy_and_rules(self, tag, s: PlanStep, v, tasks, a, b, held, delivered, surveying) -> float | None:
        if s.action in ("move", "survey"):
            path = s.path or [a, b]
            if distance_m(path[0], a) > NEAR_M or distance_m(path[-1], b) > NEAR_M:
                self.err(f"{tag}: path does not run from 'from' to 'to'")
            need = max(path_length_m(path), distance_m(a, b)) / v.speed_mps
            if s.duration_s < need * 0.99 - EPS_T:
                self.err(f"{tag}: lasts {s.duration_s:.1f} s, its path needs {need:.1f} s")
            wh = v.move_w * s.duration_s / 3600.0
            if self.chart is not None:
                self._on_chart(tag, list(path), v.min_depth_m)
            if s.action == "move":
                return wh
            t = tasks.get(s.task or "")
            if not isinstance(t, SurveyTask):
                self.err(f"{tag}: survey of something that is not a survey task")
                return None
            spec = self.catalogue[t.payload]
            if t.payload not in v.payloads:
                self.err(f"{tag}: vehicle does not carry {t.payload}")
            if self.chart is not None:
                cov, what = self._workable_coverage(t, list(path), spec.swath_m, v.min_depth_m), "the area it may work in"
            else:
                cov, what = survey_coverage(self.frame, t, list(path), spec.swath_m), "the area"
            if cov < MIN_COVERAGE:
                self.err(f"{tag}: path covers {cov:.1%} of {what}, needs {MIN_COVERAGE:.0%}")
            for other, t0, t1 in surveying[t.id]:
                if other != v.id and t0 < s.end_s - EPS_T and s.start_s < t1 - EPS_T:
                    self.err(f"{tag}: {other} surveys the same area at the same time")
            surveying[t.id].append((v.id, s.start_s, s.end_s))
            held[t.id] = (v.id, s.end_s)
            return wh + spec.power_w * s.duration_s / 3600.0
        if s.action not in ("sample", "communicate"):
            self.err(f"{tag}: unknown action")
            return None
        if s.from_ != s.to:
            self.err(f"{tag}: {s.action} must stay in place")
        t = tasks.get(s.task or "")
        if t is None:
            self.err(f"{tag}: no such task")
            return None
        if s.action == "sample":
            if not isinstance(t, SampleTask):
                self.err(f"{tag}: sample of a task that is not a sample task")
                return None
            if distance_m(a, t.point) > NEAR_M:
                self.err(f"{tag}: {distance_m(a, t.point):.1f} m from the task's point")
            zone = None if self.chart is None else self.chart.zone_at(self.frame.to_xy(a))
            if zone is not None:
                self.err(f"{tag}: samples inside keep-out area {zone.id!r}")
            if t.payload not in v.payloads:
                self.err(f"{tag}: vehicle does not carry {t.payload}")
            if t.held_by is not None and t.held_by != v.id:
                self.err(f"{tag}: the data is on board {t.held_by}, not this vehicle")
            need = float(t.duration_s or self.m.settings.sample_s)
            if s.duration_s < need - EPS_T:
                self.err(f"{tag}: lasts {s.duration_s:.1f} s, the task needs {need:.1f} s")
            held[t.id] = (v.id, s.end_s)
            return self.catalogue[t.payload].power_w * s.duration_s / 3600.0
        if distance_m(a, v.depot) > NEAR_M:
            self.err(f"{tag}: communicate away from the vehicle's depot")
        if s.duration_s < self.m.settings.communicate_s - EPS_T:
            self.err(f"{tag}: communicate lasts {s.duration_s:.1f} s, needs {self.m.settings.communicate_s:g}")
        h = held.get(t.id)
        if h is None or h[0] != v.id or h[1] > s.start_s + EPS_T:
            self.err(f"{tag}: communicates data the vehicle had not gathered before")
        else:
            delivered.add(t.id)
        return 0.0

    def _vehicles_on_chart(self) -> None:
        """No depot or position inside a keep-out area (shrunk by the contract's metre)."""
        assert self.chart is not None
        for v in self.m.vehicles:
            for what, where in (("depot", v.depot), ("position", v.position)):
                zone = None if where is None else self.chart.zone_at(self.frame.to_xy(where))
                if zone is not None:
                    self.err(f"vehicle {v.id}: its {what} is inside keep-out area {zone.id!r}")

    def _on_chart(self, tag: str, path: list, min_depth: float) -> None:
        """The chart's rules for a path: out of every keep-out area (shrunk by 1 m), and never in
        water known to be shallower than the vehicle's min_depth_m (every 5 m, 0.1 m tolerance)."""
        chart = self.chart
        assert chart is not None
        xy = self.frame.to_xy_array([tuple(p) for p in path])
        line = LineString(xy) if len(xy) > 1 else None
        if line is None or line.length == 0:
            return
        for k in self._zone_tree.query(line, predicate="intersects"):
            z = chart.zones[int(k)]
            inside = line.intersection(z.inner).length if not z.inner.is_empty else 0.0
            if inside > 0:
                self.err(f"{tag}: path enters keep-out area {z.id!r} ({inside:.1f} m inside)")
        if min_depth > 0 and chart.knows_depth:
            n = max(2, int(line.length / DEPTH_STEP_M) + 1)
            pts = shapely.get_coordinates(shapely.line_interpolate_point(line, np.linspace(0.0, line.length, n)))
            depth = chart.depth_at(pts)
            low = depth < min_depth - DEPTH_TOL_M
            if low.any():
                self.err(f"{tag}: path runs through {np.nanmin(depth):.1f} m of water, the vehicle needs {min_depth:g} m")

    def _workable_coverage(self, t: SurveyTask, path: list, swath_m: float, min_depth: float) -> float:
        chart = self.chart
        assert chart is not None
        area = self.frame.geom_to_xy(t.area.to_shapely())
        rest = area.difference(chart.keep_out) if chart.zones else area
        if min_depth > 0:
            sh = chart.shallow(min_depth)
            if not sh.is_empty:
                rest = rest.difference(sh)
        if rest.area <= 1e-6:
            return 1.0
        xy = [self.frame.to_xy(p) for p in path]
        geom = LineString(xy) if len(xy) > 1 else Point(xy[0])
        return float(geom.buffer(swath_m / 2.0, cap_style="flat").intersection(rest).area / rest.area)

    def _collisions(self, stays: dict[str, list[tuple[str, float, float]]]) -> None:
        locs = self.plan.locations
        place: dict[str, str] = {}
        # representatives by latitude row: points in rows further apart than 1 m of latitude are
        # more than SAME_PLACE_M apart, so only neighbouring rows are compared (was every pair)
        rows: dict[int, list[str]] = defaultdict(list)
        row_deg = SAME_PLACE_M / 110_000.0
        for name, xy in locs.items():
            r = math.floor(xy[1] / row_deg)
            near = (p for k in (r - 1, r, r + 1) for p in rows.get(k, ()) if distance_m(locs[p], xy) < SAME_PLACE_M)
            place[name] = next(near, name)
            if place[name] == name:
                rows[r].append(name)
        merged: dict[str, list[tuple[str, float, float]]] = defaultdict(list)
        for name, occ in stays.items():
            merged[place.get(name, name)].extend(occ)
        for name, occ in merged.items():
            occ.sort(key=lambda o: o[1])
            for i, (v1, a1, d1) in enumerate(occ):
                for v2, a2, d2 in occ[i + 1 :]:
                    if v1 != v2 and a2 < d1 - EPS_T and a1 < d2 - EPS_T:
                        self.err(f"collision: {v1} and {v2} are both at {name} ({max(a1, a2):.1f} s)")


def chart_problems(mission: Mission, plan: PlanDocument) -> list[str]:
    """Only the chart's rules (contract v1.2), for a plan about to be dispatched under `mission`
    (its chart may have changed since planning): no path into a keep-out area or water too
    shallow for its vehicle, no depot, position or sample point in a keep-out area."""
    c = _Checker(mission, plan)
    if c.chart is None:
        return []
    vehicles = {v.id: v for v in mission.vehicles}
    c._vehicles_on_chart()
    for i, s in enumerate(plan.steps):
        v = vehicles.get(s.vehicle)
        if v is None:
            continue
        tag = f"step {i} ({s.vehicle} {s.action} {s.task or ''})".replace(" )", ")")
        if s.action in ("move", "survey") and s.path:
            c._on_chart(tag, list(s.path), v.min_depth_m)
        elif s.action == "sample":
            a = plan.locations.get(s.from_)
            zone = None if a is None else c.chart.zone_at(c.frame.to_xy(a))
            if zone is not None:
                c.err(f"{tag}: samples inside keep-out area {zone.id!r}")
    return c.problems


@dataclass(frozen=True)
class PartWater:
    """What the chart says of one vehicle's part (the pre-flight's `chart` item)."""

    charted: bool  # the mission has keep-out areas or depth at all
    knows_depth: bool
    zones: int  # keep-out areas on the chart
    path_m: float  # length of the part's moves and surveys
    unknown_m: float  # of which no depth is known (outside the soundings)
    least_m: float | None  # least known water along them
    min_depth_m: float
    problems: list[str]


def parts_water(mission: Mission, plan: PlanDocument, vehicles: list[str]) -> dict[str, PartWater]:
    """The chart's rules (as `chart_problems`) and the water along each vehicle's paths, read every
    DEPTH_STEP_M: what a dispatch shows the operator was checked, and where depth is not known.
    One chart for all of them (its triangulation is the cost)."""
    c = _Checker(mission, plan)
    return {vid: _part_water(c, mission.vehicle(vid), plan) for vid in vehicles}


def _part_water(c: _Checker, v: Vehicle, plan: PlanDocument) -> PartWater:
    c.problems = []
    paths = [list(s.path) for s in plan.steps if s.vehicle == v.id and s.action in ("move", "survey")
             and s.path and len(s.path) > 1]
    total = sum(path_length_m(p) for p in paths)
    chart = c.chart
    if chart is None:
        return PartWater(False, False, 0, total, total, None, v.min_depth_m, [])
    for k, p in enumerate(paths):
        c._on_chart(f"path {k + 1} of {len(paths)}", p, v.min_depth_m)
    for what, where in (("depot", v.depot), ("position", v.position)):
        zone = None if where is None else chart.zone_at(c.frame.to_xy(where))
        if zone is not None:
            c.err(f"its {what} is inside keep-out area {zone.id!r}")
    unknown, least = total, None
    if chart.knows_depth and paths:
        unknown, lows = 0.0, []
        for p in paths:
            line = LineString(c.frame.to_xy_array([tuple(q) for q in p]))
            n = max(2, int(line.length / DEPTH_STEP_M) + 1)
            pts = shapely.get_coordinates(shapely.line_interpolate_point(line, np.linspace(0.0, line.length, n)))
            depth = chart.depth_at(pts)
            known = np.isfinite(depth)
            unknown += line.length * float((~known).sum()) / n
            if known.any():
                lows.append(float(np.nanmin(depth)))
        least = min(lows) if lows else None
    return PartWater(True, chart.knows_depth, len(chart.zones), total, unknown, least, v.min_depth_m, list(c.problems))


def check_plan(mission: Mission, plan: PlanDocument) -> CheckReport:
    problems = _Checker(mission, plan).run()
    return CheckReport(valid=not problems, problems=problems[:50])
