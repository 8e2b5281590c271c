"""A mission compiled for planning: named locations, survey paths, durations and energies.

Every engine, the decoder and the rule checker read the same `Instance`, so a duration or an
energy is computed in one place. Names of locations are the ones the plan document shows
(`noptilus-1-depot`, `area-1-entry`); PDDL names are derived separately (see `pddl_problem`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from functools import cached_property

import shapely

from ..models.mission import Mission, SampleTask, SurveyTask
from .chart import DEPTH_TOL_M, Chart
from .chart_survey import describe_cut, survey_on_chart
from .coverage import CoveragePlan, plan_coverage
from .geo import LocalFrame, LonLat, distance_m
from .sea_paths import SeaPaths
from .seagraph import RoutesTimeout

SAME_PLACE_M = 1.0  # the contract's checker treats locations closer than this as one place
# the payload a held task's data stands for (only its holder carries it): see compile_mission
HELD_PAYLOAD_PREFIX = "held-"


@dataclass(frozen=True)
class Location:
    name: str
    lonlat: LonLat


@dataclass(frozen=True)
class VehicleInfo:
    id: str
    speed: float
    battery_wh: float
    move_w: float
    payloads: frozenset[str]
    depot: str
    start: str
    available: bool
    min_depth: float = 0.0  # the least water it moves in, where the chart knows the depth


    @property
    def move_wh_per_m(self) -> float:
        return self.move_w / (self.speed * 3600.0)


@dataclass(frozen=True)
class TaskInfo:
    id: str
    type: str  # "survey" | "sample"
    payload: str
    power_w: float
    locs: tuple[str, ...]  # sample: (point,); survey: (entry, exit)
    path: tuple[LonLat, ...] = ()  # survey: entry -> exit
    length_m: float = 0.0
    sample_s: float = 0.0
    coverage: CoveragePlan | None = None

    @property
    def is_survey(self) -> bool:
        return self.type == "survey"


@dataclass(frozen=True)
class ChartIssue:
    """Something on the chart that makes the mission unsolvable as stated."""

    kind: str  # "in_keep_out" | "too_shallow" | "no_workable_water" | "unreachable"
    message: str
    task: str | None = None
    vehicle: str | None = None
    area: str | None = None  # the keep-out area's id
    depth_m: float | None = None  # the depth found there
    need_m: float | None = None  # the least depth a vehicle needs


@dataclass
class Instance:
    mission: Mission
    frame: LocalFrame
    locations: dict[str, Location]
    vehicles: dict[str, VehicleInfo]
    tasks: dict[str, TaskInfo]
    communicate_s: float
    chart: Chart | None = None
    sea: SeaPaths | None = None  # the ways round the chart, per depth class (None: straight lines)
    chart_issues: list[ChartIssue] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # what the chart made the plan leave out
    _dist: dict[tuple[str, str], float] = field(default_factory=dict, repr=False)

    # -- geometry -------------------------------------------------------------------------------
    def dist(self, a: str, b: str) -> float:
        """Metres between two places: the geodesic, or on a chart the longest of the classes' ways."""
        if a == b:
            return 0.0
        if self.sea is not None:
            return self.sea.common(a, b)
        key = (a, b) if a < b else (b, a)
        d = self._dist.get(key)
        if d is None:
            d = distance_m(self.locations[a].lonlat, self.locations[b].lonlat)
            self._dist[key] = d
        return d

    def lonlat(self, loc: str) -> LonLat:
        return self.locations[loc].lonlat

    def move_m(self, v: str, a: str, b: str) -> float:
        """Metres vehicle v travels from a to b (round the chart for its depth)."""
        if a == b:
            return 0.0
        if self.sea is None:
            return self.dist(a, b)
        return self.sea.m(self.sea.klass(self.vehicles[v].min_depth), a, b)

    def move_path(self, v: str, a: str, b: str) -> list[LonLat]:
        """The polyline vehicle v follows from a to b."""
        if self.sea is not None and a != b:
            way = self.sea.way(self.sea.klass(self.vehicles[v].min_depth), a, b)
            if way is not None:
                return [self.lonlat(a), *way[1:-1], self.lonlat(b)]
        return [self.lonlat(a), self.lonlat(b)]

    # -- durations and energies (the contract's energy model) ----------------------------------
    def move_s(self, v: str, a: str, b: str) -> float:
        return self.move_m(v, a, b) / self.vehicles[v].speed

    def move_wh(self, v: str, a: str, b: str) -> float:
        return self.vehicles[v].move_w * self.move_s(v, a, b) / 3600.0

    def survey_s(self, v: str, t: str) -> float:
        return self.tasks[t].length_m / self.vehicles[v].speed

    def survey_wh(self, v: str, t: str) -> float:
        veh, task = self.vehicles[v], self.tasks[t]
        return (veh.move_w + task.power_w) * self.survey_s(v, t) / 3600.0

    def sample_wh(self, t: str) -> float:
        task = self.tasks[t]
        return task.power_w * task.sample_s / 3600.0

    def task_s(self, v: str, t: str) -> float:
        task = self.tasks[t]
        return self.survey_s(v, t) if task.is_survey else task.sample_s

    def task_wh(self, v: str, t: str) -> float:
        return self.survey_wh(v, t) if self.tasks[t].is_survey else self.sample_wh(t)

    def capable(self, v: str, t: str) -> bool:
        veh = self.vehicles[v]
        return veh.available and self.tasks[t].payload in veh.payloads

    @cached_property
    def active_vehicles(self) -> list[str]:
        return [v for v, info in self.vehicles.items() if info.available]

    def round_trip(self, v: str, t: str) -> tuple[float, float]:
        """(seconds, Wh) for vehicle v to do task t alone: start -> task -> depot, communicate."""
        veh, task = self.vehicles[v], self.tasks[t]
        entry, exit_ = task.locs[0], task.locs[-1]
        best_s, best_wh = float("inf"), float("inf")
        for a, b in ((entry, exit_), (exit_, entry)) if task.is_survey else ((entry, entry),):
            s = self.move_s(v, veh.start, a) + self.task_s(v, t) + self.move_s(v, b, veh.depot)
            wh = self.move_wh(v, veh.start, a) + self.task_wh(v, t) + self.move_wh(v, b, veh.depot)
            if wh < best_wh:
                best_s, best_wh = s + self.communicate_s, wh
        return best_s, best_wh


class _LocationBook:
    """Names locations and merges points closer than SAME_PLACE_M, as the checker would."""

    # A degree of latitude is at least 110,574 m long, so two points whose latitudes differ by
    # more than this many degrees are more than SAME_PLACE_M apart: only the neighbouring rows
    # need a geodesic check (a mission of 1,000 tasks: 1M distance calls -> a few thousand).
    ROW_DEG = SAME_PLACE_M / 110_000.0

    def __init__(self) -> None:
        self.locations: dict[str, Location] = {}
        self._rows: dict[int, list[tuple[int, Location]]] = {}

    def add(self, name: str, lonlat: LonLat, *, merge: bool = True) -> str:
        row = math.floor(float(lonlat[1]) / self.ROW_DEG)
        if merge:
            near = [(i, loc) for r in (row - 1, row, row + 1) for i, loc in self._rows.get(r, ())
                    if distance_m(loc.lonlat, lonlat) < SAME_PLACE_M]
            if near:  # the first one added, as a scan in insertion order would find
                return min(near, key=lambda x: x[0])[1].name
        loc = Location(name, (float(lonlat[0]), float(lonlat[1])))
        self._rows.setdefault(row, []).append((len(self.locations), loc))
        self.locations[name] = loc
        return name


class CompileTimeout(TimeoutError):
    """The mission was not compiled by its deadline."""


def compile_mission(mission: Mission, stop_at: float | None = None) -> Instance:
    """Turn a validated mission into an Instance. Raises ValueError for geometry it cannot cover.

    `stop_at` (time.perf_counter()): the surveys' coverage paths, nearly all of the time this
    takes (~1 ms each, several on a loaded machine), are abandoned then with `CompileTimeout`.
    """
    frame = LocalFrame.around(v.depot for v in mission.vehicles)
    catalogue = mission.catalogue()
    book = _LocationBook()
    chart = Chart.of(mission, frame) if (mission.keep_out or (mission.depth and mission.depth.soundings)) else None
    if chart is not None and chart.empty:
        chart = None
    # data already on board (replanning): a payload of its own that only the holder carries
    # keeps every engine, the PDDL encoding and the diagnosis honest without special cases
    held_payload = {t.id: f"{HELD_PAYLOAD_PREFIX}{t.id}" for t in mission.tasks if isinstance(t, SampleTask) and t.held_by}
    extra_payloads: dict[str, set[str]] = {}
    for t in mission.tasks:
        if t.id in held_payload:
            extra_payloads.setdefault(t.held_by, set()).add(held_payload[t.id])  # type: ignore[union-attr]
    vehicles: dict[str, VehicleInfo] = {}
    for v in mission.vehicles:
        # depots are never merged with each other: two vehicles sharing one is a diagnosis
        depot = book.add(f"{v.id}-depot", v.depot, merge=False)
        start = depot
        if v.position is not None and distance_m(v.position, v.depot) >= SAME_PLACE_M:
            start = book.add(f"{v.id}-start", v.position)
        vehicles[v.id] = VehicleInfo(
            id=v.id,
            speed=v.speed_mps,
            battery_wh=v.battery_wh,
            move_w=v.move_w,
            payloads=frozenset(v.payloads) | frozenset(extra_payloads.get(v.id, ())),
            depot=depot,
            start=start,
            available=v.available,
            min_depth=float(v.min_depth_m) if chart is not None and chart.knows_depth else 0.0,
        )
    hint = _depot_centre(mission, frame)
    tasks: dict[str, TaskInfo] = {}
    charted = _Charted(chart, mission, vehicles, frame) if chart is not None else None
    for t in mission.tasks:
        spec = catalogue[t.payload]
        if stop_at is not None and isinstance(t, SurveyTask) and time.perf_counter() > stop_at:
            raise CompileTimeout(f"compiling the mission's {len(mission.tasks)} tasks was not done in time")
        if isinstance(t, SampleTask):
            loc = book.add(f"{t.id}-point", t.point)
            tasks[t.id] = TaskInfo(
                id=t.id,
                type="sample",
                payload=held_payload.get(t.id, t.payload),
                power_w=spec.power_w,
                locs=(loc,),
                sample_s=float(t.duration_s or mission.settings.sample_s),
            )
            if charted is not None and not t.held_by:
                charted.sample(t)
        elif charted is not None:
            tasks[t.id] = charted.survey(t, spec.swath_m, spec.power_w, hint, book)
        else:
            tasks[t.id] = _compile_survey(t, spec.swath_m, spec.power_w, frame, hint, book)
    inst = Instance(
        mission=mission,
        frame=frame,
        locations=book.locations,
        vehicles=vehicles,
        tasks=tasks,
        communicate_s=float(mission.settings.communicate_s),
    )
    if charted is not None:
        try:
            charted.finish(inst, stop_at)
        except RoutesTimeout as e:
            raise CompileTimeout(str(e)) from e
    return inst


class _Charted:
    """What the chart adds to compiling: the checks of places, surveys cut to the workable water,
    the ways round, and who may do each task (a task some capable vehicles may not do gets a
    payload of its own that only the others carry: every engine, the PDDL encoding and the
    diagnosis then agree without knowing of the chart, as with held data)."""

    def __init__(self, chart: Chart, mission: Mission, vehicles: dict[str, VehicleInfo], frame: LocalFrame) -> None:
        self.chart, self.mission, self.vehicles, self.frame = chart, mission, vehicles, frame
        self.issues: list[ChartIssue] = []
        self.notes: list[str] = []
        self.allowed: dict[str, set[str]] = {}  # task -> vehicles the chart lets do it
        self.reasons = {z.id: z.reason for z in chart.zones}
        for v in mission.vehicles:
            info = vehicles[v.id]
            for what, where in (("depot", v.depot), ("position", v.position)):
                if where is None or (what == "position" and info.start == info.depot):
                    continue
                xy = frame.to_xy(where)
                zone = chart.zone_at(xy)
                if zone is not None:
                    self.issues.append(ChartIssue(
                        "in_keep_out", f"{v.id}'s {what} is inside keep-out area {zone.id!r} ({zone.reason or 'keep-out'}).",
                        vehicle=v.id, area=zone.id))
                depth = chart.too_shallow(xy, info.min_depth)
                if depth is not None:
                    self.issues.append(ChartIssue(
                        "too_shallow", f"{v.id}'s {what} is in {depth:.1f} m of water; {v.id} needs {info.min_depth:g} m.",
                        vehicle=v.id, depth_m=round(depth, 2), need_m=info.min_depth))

    def _capable(self, payload: str) -> list[VehicleInfo]:
        return [v for v in self.vehicles.values() if v.available and payload in v.payloads]

    def sample(self, t: SampleTask) -> None:
        xy = self.frame.to_xy(t.point)
        zone = self.chart.zone_at(xy)
        if zone is not None:
            self.issues.append(ChartIssue(
                "in_keep_out", f"Task {t.id}'s point is inside keep-out area {zone.id!r} ({zone.reason or 'keep-out'}).",
                task=t.id, area=zone.id))
            return
        capable = self._capable(t.payload)
        depth = float(self.chart.depth_at([xy])[0])  # once, not once a vehicle (30 vehicles: 30 look-ups)
        ok = {v.id for v in capable if not (math.isfinite(depth) and depth < v.min_depth - DEPTH_TOL_M)}
        if capable and not ok:
            need = min(v.min_depth for v in capable)
            self.issues.append(ChartIssue(
                "too_shallow", f"Task {t.id}'s point is in {depth:.1f} m of water; the vehicles with {t.payload} need "
                f"at least {need:g} m.", task=t.id, depth_m=round(depth, 2), need_m=need))
        self.allowed[t.id] = ok

    def survey(self, t: SurveyTask, swath_m: float, power_w: float, hint: tuple[float, float],
               book: _LocationBook) -> TaskInfo:
        area = self.frame.geom_to_xy(t.area.to_shapely())
        capable = self._capable(t.payload)
        res = survey_on_chart(self.chart, area, swath_m, {v.id: v.min_depth for v in capable}, hint)  # type: ignore[arg-type]
        self.allowed[t.id] = res.vehicles
        who = ", ".join(sorted(res.vehicles)) or "its vehicles"
        note = describe_cut(t.id, res.cut, res.area_m2, res.depth_m, who, self.reasons)
        if note:
            self.notes.append(note)
        if res.path is None:
            parts = [f"{100 * m2 / res.area_m2:.0f} % {'shallow' if k == 'shallow' else 'in ' + repr(k)}"
                     for k, m2 in res.cut.items() if k != "unknown"]
            self.issues.append(ChartIssue(
                "no_workable_water", f"Survey {t.id} has nothing left to work in ({', '.join(parts) or 'no water'}).",
                task=t.id, area=next((k for k in res.cut if k not in ("shallow", "unknown")), None),
                need_m=res.depth_m or None))
            res.path = [tuple(area.representative_point().coords[0])] * 2  # type: ignore[list-item]
        path = tuple(self.frame.path_to_lonlat(res.path))
        entry = book.add(f"{t.id}-entry", path[0])
        exit_ = book.add(f"{t.id}-exit", path[-1])
        if entry == exit_:
            exit_ = book.add(f"{t.id}-exit", path[-1], merge=False)
        length = sum(distance_m(path[i], path[i + 1]) for i in range(len(path) - 1))
        return TaskInfo(id=t.id, type="survey", payload=t.payload, power_w=power_w, locs=(entry, exit_),
                        path=path, length_m=length)

    def finish(self, inst: Instance, stop_at: float | None) -> None:
        depths = [v.min_depth for v in inst.vehicles.values() if v.available] or [0.0]
        inst.chart = self.chart
        inst.sea = SeaPaths.build(self.chart, self.frame, {n: loc.lonlat for n, loc in inst.locations.items()}, depths,
                                  stop_at)
        sea = inst.sea
        for tid, task in inst.tasks.items():
            allowed = self.allowed.get(tid)
            if allowed is None:
                continue
            reach = set()
            for vid in allowed:
                v = inst.vehicles[vid]
                k = sea.klass(v.min_depth)
                if all(sea.reachable(k, v.start, loc) and sea.reachable(k, loc, v.depot) for loc in task.locs):
                    reach.add(vid)
            if allowed and not reach and not any(i.task == tid for i in self.issues):
                self.issues.append(ChartIssue(
                    "unreachable", f"Task {tid} cannot be reached: no way round the keep-out areas and shallow water "
                    f"from the depot of {', '.join(sorted(allowed))}.", task=tid))
            self.allowed[tid] = reach
        _restrict(inst, self.allowed)
        if self.chart.knows_depth:
            unknown = [n for n, loc in inst.locations.items()
                       if not self.chart.hull.contains(shapely.Point(self.frame.to_xy(loc.lonlat)))]
            if unknown:
                self.notes.append(f"No depth is known at {len(unknown)} of the plan's {len(inst.locations)} places "
                                  f"(outside the soundings): there the plan cannot tell how deep the water is.")
        elif any(v.min_depth_m > 0 for v in self.mission.vehicles):
            self.notes.append("The mission has no depth data: no vehicle's min_depth_m could be checked.")
        inst.chart_issues = self.issues
        inst.notes = self.notes


def _restrict(inst: Instance, allowed: dict[str, set[str]]) -> None:
    """Give each task that only some of its capable vehicles may do a payload of its own."""
    keys: dict[tuple[str, frozenset[str]], str] = {}
    extra: dict[str, set[str]] = {}
    for tid, task in list(inst.tasks.items()):
        ok = allowed.get(tid)
        if ok is None:
            continue
        capable = {v for v, info in inst.vehicles.items() if info.available and task.payload in info.payloads}
        if ok >= capable:
            continue
        key = (task.payload, frozenset(ok))
        name = keys.setdefault(key, f"{task.payload}~chart{len(keys) + 1}")
        inst.tasks[tid] = replace(task, payload=name)
        for v in ok:
            extra.setdefault(v, set()).add(name)
    for v, names in extra.items():
        inst.vehicles[v] = replace(inst.vehicles[v], payloads=inst.vehicles[v].payloads | frozenset(names))


def _depot_centre(mission: Mission, frame: LocalFrame) -> tuple[float, float]:
    pts = [frame.to_xy(v.depot) for v in mission.vehicles if v.available] or [(0.0, 0.0)]
    return (sum(p[0] for p in pts) / len(pts), sum(p[1] for p in pts) / len(pts))


def _compile_survey(
    t: SurveyTask,
    swath_m: float,
    power_w: float,
    frame: LocalFrame,
    hint: tuple[float, float],
    book: _LocationBook,
) -> TaskInfo:
    poly_xy = frame.geom_to_xy(t.area.to_shapely())
    cov = plan_coverage(poly_xy, swath_m, start_hint=hint, end_hint=hint)  # type: ignore[arg-type]
    path = tuple(frame.path_to_lonlat(cov.path))
    entry = book.add(f"{t.id}-entry", path[0])
    exit_ = book.add(f"{t.id}-exit", path[-1])
    if entry == exit_:
        # a closed sweep: give the exit its own name so the survey still moves between two places
        exit_ = book.add(f"{t.id}-exit", path[-1], merge=False)
    length = sum(distance_m(path[i], path[i + 1]) for i in range(len(path) - 1))
    return TaskInfo(
        id=t.id,
        type="survey",
        payload=t.payload,
        power_w=power_w,
        locs=(entry, exit_),
        path=path,
        length_m=length,
        coverage=cov,
    )
