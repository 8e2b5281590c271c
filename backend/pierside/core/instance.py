"""A mission compiled for planning: named locations, survey paths, durations and energies.

Every engine, the decoder and the rule checker read the same `Instance`, so a duration or an
energy is computed in one place. Names of locations are the ones the plan document shows
(`noptilus-1-depot`, `area-1-entry`); PDDL names are derived separately (see `pddl_problem`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import cached_property

from ..models.mission import Mission, SampleTask, SurveyTask
from .coverage import CoveragePlan, plan_coverage
from .geo import LocalFrame, LonLat, distance_m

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


@dataclass
class Instance:
    mission: Mission
    frame: LocalFrame
    locations: dict[str, Location]
    vehicles: dict[str, VehicleInfo]
    tasks: dict[str, TaskInfo]
    communicate_s: float
    _dist: dict[tuple[str, str], float] = field(default_factory=dict, repr=False)

    # -- geometry -------------------------------------------------------------------------------
    def dist(self, a: str, b: str) -> float:
        if a == b:
            return 0.0
        key = (a, b) if a < b else (b, a)
        d = self._dist.get(key)
        if d is None:
            d = distance_m(self.locations[a].lonlat, self.locations[b].lonlat)
            self._dist[key] = d
        return d

    def lonlat(self, loc: str) -> LonLat:
        return self.locations[loc].lonlat

    # -- durations and energies (the contract's energy model) ----------------------------------
    def move_s(self, v: str, a: str, b: str) -> float:
        return self.dist(a, b) / self.vehicles[v].speed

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
        )
    hint = _depot_centre(mission, frame)
    tasks: dict[str, TaskInfo] = {}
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
        else:
            tasks[t.id] = _compile_survey(t, spec.swath_m, spec.power_w, frame, hint, book)
    return Instance(
        mission=mission,
        frame=frame,
        locations=book.locations,
        vehicles=vehicles,
        tasks=tasks,
        communicate_s=float(mission.settings.communicate_s),
    )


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
