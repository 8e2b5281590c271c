"""A kinematic fleet that follows the maneuvers of a plan in a `Sea`.

Each vehicle is a point with a depth, a heading and a battery. Water-relative speed is the
vehicle's cruise speed; ground velocity = heading * speed + current. On a leg the vehicle
crabs into the cross-current to stay on the straight line to its next waypoint, so the cross
component costs along-track speed and the along component adds to or takes from it. Depth
changes happen in place at the sea's vertical rates (an LAUV spiralling down to work a few
metres above the bottom). A survey's corners cost extra turning time; a PopUp surfaces, waits for a
GPS fix and dives back; samples and communicates are timed holds that end a fraction of a
second late. Energy: propulsion (`move_w`, scaled by (water speed / cruise speed)^3 when a
scheduled goto paces itself) while moving or changing depth, the payload's power while it is on,
and the sea's extra cost of currents (moving and station keeping).

Execution (untimed, as DUNE ran NEPTUS's plans in the paper): each vehicle runs its maneuvers
back to back as fast as it can; the plan's start times are not waited for. Timed plans
(`timed=True`) wait and pace as `maneuvers` describes (ScheduledGoto arrivals on the padded
schedule).

Every plan step gets a record: planned start and end (in simulation seconds: the plan's time plus
the simulation time at which the plan was switched in), actual start (the first phase that is
not waiting for the schedule) and actual end (its last maneuver done: a move's PopUp counts in
the move, as on the vehicles). `discrepancy()` is the paper's Table I over the records done.

The simulator steps with a fixed `dt`; inside a step each vehicle carries its remaining time over
phase ends and waypoints, so durations do not depend on `dt` except through how often the
current is sampled. Random draws (GPS fix times, turns, gusts, jitter) happen at the start of a
maneuver from each vehicle's own seeded stream: a run is a pure function of (plan, mission,
seed, sea, timed, padding, dt).
"""

from __future__ import annotations

import math
import random
import time
from dataclasses import dataclass, field
from typing import Any, Literal

from ..core.dune_timing import loiter_join_s
from ..core.geo import LocalFrame
from ..models.mission import Mission
from ..models.plan import PlanDocument
from . import ledger
from . import maneuvers as mv
from .sea import Sea

DEFAULT_DT_S = 2.0
MIN_GROUND_MPS = 0.05
PACE_MIN_FRACTION = 0.3  # a scheduled goto never goes slower than this fraction of its cruise speed
AT_POINT_M = 2.0
TRANSIT_DEPTH_M = mv.TRANSIT_DEPTH_M

# phase kinds
VERT, TRAVEL, HOLD, WAIT = 0, 1, 2, 3


class _Phase:
    __slots__ = ("kind", "depth", "left_s", "until", "wps", "wi", "alt", "deadline", "moving", "survey",
                 "turn_left", "label")

    def __init__(self, kind: int, *, depth: float = 0.0, left_s: float = 0.0, until: float = 0.0,
                 wps: list[tuple[float, float]] | None = None, alt: float | None = None,
                 deadline: float | None = None, moving: bool = False, survey: bool = False,
                 label: str = "") -> None:
        self.kind = kind
        self.depth = depth
        self.left_s = left_s
        self.until = until
        self.wps = wps or []
        self.wi = 0
        self.alt = alt
        self.deadline = deadline
        self.moving = moving
        self.survey = survey
        self.turn_left = 0.0
        self.label = label


@dataclass
class _Man:
    m: mv.Maneuver
    key: tuple[int, int]  # (plan number, step index)
    xy: tuple[float, float]
    pts: list[tuple[float, float]]
    arrival: float | None  # absolute sim time (scheduled gotos)
    payload_w: float


@dataclass
class StepRecord:
    plan_no: int
    plan_id: str
    step: int
    vehicle: str
    action: str
    task: str | None
    planned_start_s: float
    planned_duration_s: float
    actual_start_s: float | None = None
    actual_end_s: float | None = None
    status: str = "pending"  # pending | running | done | abandoned | cancelled
    waited_s: float = 0.0

    @property
    def planned_end_s(self) -> float:
        return self.planned_start_s + self.planned_duration_s

    @property
    def actual_duration_s(self) -> float | None:
        if self.actual_start_s is None or self.actual_end_s is None:
            return None
        return self.actual_end_s - self.actual_start_s

    def to_dict(self) -> dict[str, Any]:
        return {
            "plan_no": self.plan_no, "plan_id": self.plan_id, "step": self.step, "vehicle": self.vehicle,
            "action": self.action, "task": self.task, "planned_start_s": round(self.planned_start_s, 3),
            "planned_duration_s": round(self.planned_duration_s, 3),
            "actual_start_s": None if self.actual_start_s is None else round(self.actual_start_s, 3),
            "actual_end_s": None if self.actual_end_s is None else round(self.actual_end_s, 3),
            "status": self.status, "waited_s": round(self.waited_s, 3),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> StepRecord:
        return cls(plan_no=d["plan_no"], plan_id=d["plan_id"], step=d["step"], vehicle=d["vehicle"],
                   action=d["action"], task=d.get("task"), planned_start_s=d["planned_start_s"],
                   planned_duration_s=d["planned_duration_s"], actual_start_s=d.get("actual_start_s"),
                   actual_end_s=d.get("actual_end_s"), status=d.get("status", "pending"),
                   waited_s=d.get("waited_s", 0.0))


@dataclass
class _Vehicle:
    id: str
    speed: float
    move_w: float
    x: float
    y: float
    depth: float
    battery: float
    rng: random.Random
    heading: float = 0.0  # radians, compass (0 = north, clockwise)
    ground_speed: float = 0.0
    queue: list[_Man] = field(default_factory=list)
    mi: int = 0
    phases: list[_Phase] = field(default_factory=list)
    pi: int = 0
    status: str = "idle"  # idle | active | done | battery_empty | aborted
    gust: tuple[float, float] = (0.0, 0.0)
    held: set[str] = field(default_factory=set)
    delivered: set[str] = field(default_factory=set)
    energy_used_wh: float = 0.0
    distance_m: float = 0.0
    payload_on: str | None = None

    @property
    def man(self) -> _Man | None:
        return self.queue[self.mi] if self.mi < len(self.queue) else None


def _angle_between(a: tuple[float, float], b: tuple[float, float], c: tuple[float, float]) -> float:
    h1 = math.atan2(b[0] - a[0], b[1] - a[1])
    h2 = math.atan2(c[0] - b[0], c[1] - b[1])
    d = (h2 - h1 + math.pi) % (2 * math.pi) - math.pi
    return d


class FleetSimulator:
    kind: Literal["sim"] = "sim"

    def __init__(
        self,
        plan: PlanDocument,
        mission: Mission,
        *,
        sea: Sea | str = "realistic",
        seed: int = 0,
        timed: bool = False,
        padding_s: float = 0.0,
        dt: float = DEFAULT_DT_S,
        popup_after_m: float = mv.POPUP_AFTER_M,
    ) -> None:
        self.seed = int(seed)
        self.sea = sea if isinstance(sea, Sea) else Sea(sea, self.seed)
        self.dt = float(dt)
        self.timed = bool(timed)
        self.padding_s = float(padding_s)
        self.popup_after_m = popup_after_m
        self.frame = LocalFrame.around(v.depot for v in mission.vehicles)
        self.t = 0.0
        self.events: list[dict[str, Any]] = []
        self.delivered_at: dict[str, float] = {}  # task -> sim time its data was delivered
        self.records: dict[tuple[int, int], StepRecord] = {}
        self.plans: list[dict[str, Any]] = []  # [{plan_id, mission_id, offset_s}]
        self.vehicles: dict[str, _Vehicle] = {}
        for v in mission.vehicles:
            x, y = self.frame.to_xy(v.start)
            self.vehicles[v.id] = _Vehicle(
                id=v.id, speed=float(v.speed_mps), move_w=float(v.move_w), x=x, y=y, depth=0.0,
                battery=float(v.battery_wh), rng=random.Random(f"pierside-sim-{self.seed}-{v.id}"))
        self.plan = plan
        self.mission = mission
        self._load(plan, mission)

    # -- loading plans ----------------------------------------------------------------------
    def _load(self, plan: PlanDocument, mission: Mission, vehicles: set[str] | None = None,
              home: bool = False) -> None:
        """Switch `plan` in for `vehicles` (all when None; the others go on with their parts). A
        `home` plan is one vehicle's way home: the fleet's plan and mission stay the ones before."""
        no = len(self.plans)
        offset = self.t
        self.plans.append({"plan_id": plan.id, "mission_id": plan.mission_id, "offset_s": round(offset, 3),
                           "timed": self.timed, "padding_s": self.padding_s,
                           "vehicles": sorted(vehicles) if vehicles is not None else None, "home": home})
        if not home:
            self.plan, self.mission = plan, mission
        catalogue = mission.catalogue()
        schedule = mv.padded_schedule(plan, self.padding_s) if self.timed else None
        for i, s in enumerate(plan.steps):
            if vehicles is not None and s.vehicle not in vehicles:
                continue
            start = schedule[i] if schedule is not None else float(s.start_s)
            self.records[(no, i)] = StepRecord(plan_no=no, plan_id=plan.id, step=i, vehicle=s.vehicle,
                                               action=s.action, task=s.task, planned_start_s=offset + start,
                                               planned_duration_s=float(s.duration_s))
        for vid, veh in self.vehicles.items():
            if vehicles is not None and vid not in vehicles:
                continue
            try:
                mans = mv.vehicle_maneuvers(plan, mission, vid, timed=self.timed, padding_s=self.padding_s,
                                            popup_after_m=self.popup_after_m, schedule=schedule)
            except KeyError:
                mans = []
            queue = []
            for m in mans:
                pts = [self.frame.to_xy(p) for p in m.points] if isinstance(m, mv.FollowPath) else []
                arrival = offset + m.arrival_s if isinstance(m, mv.ScheduledGoto) else None
                pw = catalogue[m.payload].power_w if m.payload and m.payload in catalogue else 0.0
                queue.append(_Man(m, (no, m.step), self.frame.to_xy(m.lonlat), pts, arrival, float(pw)))
            veh.queue, veh.mi, veh.phases, veh.pi = queue, 0, [], 0
            veh.payload_on = None
            self._hand_overs(no, vid, {m.key for m in queue})
            if veh.status in ("idle", "active", "done", "aborted"):
                veh.status = "active" if queue else "done"

    def _hand_overs(self, no: int, vid: str, maneuvered: set[tuple[int, int]]) -> None:
        """A replan's hand-over of data on board has no maneuver (`maneuvers`): done where the
        vehicle is as its part starts."""
        for key, rec in self.records.items():
            if key[0] == no and rec.vehicle == vid and key not in maneuvered and rec.status == "pending":
                rec.status, rec.actual_start_s, rec.actual_end_s = "running", self.t, self.t
                self._event("start", rec)
                rec.status = "done"
                self._event("end", rec)

    def _switch(self, plan: PlanDocument, mission: Mission, vehicles: set[str] | None = None,
                home: bool = False) -> None:
        """Continue from where every vehicle (or only `vehicles`) is on a new plan (its t = 0 is
        now). A step in progress is abandoned; steps not started are cancelled; a vehicle stopped by
        an abort goes on with the new plan; the vehicles not named go on with their parts."""
        self._check_plan(plan, mission)
        self._stop_steps(vehicles)
        self._load(plan, mission, vehicles, home)

    def _check_plan(self, plan: PlanDocument, mission: Mission) -> None:
        """ValueError, before anything changes, when the fleet cannot follow `plan` (a vehicle it
        does not have, a step whose maneuvers cannot be built)."""
        unknown = {s.vehicle for s in plan.steps} - set(self.vehicles)
        if unknown:
            raise ValueError(f"the plan has steps for vehicles this fleet does not have: {sorted(unknown)}")
        try:
            for vid in {s.vehicle for s in plan.steps}:
                mv.vehicle_maneuvers(plan, mission, vid, timed=self.timed, padding_s=self.padding_s,
                                     popup_after_m=self.popup_after_m)
        except Exception as e:  # noqa: BLE001 - whatever the plan holds, the running fleet goes on unharmed
            raise ValueError(f"the fleet cannot follow plan {plan.id}: {type(e).__name__}: {e}") from e

    def _stop_steps(self, vehicles: set[str] | None) -> None:
        """A step in progress is abandoned (its data does not count); steps not started are cancelled."""
        for rec in self.records.values():
            if vehicles is not None and rec.vehicle not in vehicles:
                continue
            if rec.status == "running":
                rec.status = "abandoned"
                rec.actual_end_s = self.t
                self._event("abandoned", rec)
            elif rec.status == "pending":
                rec.status = "cancelled"

    def stop(self, vehicles: set[str] | None = None) -> None:
        """Abort: the named vehicles (all when None) stop where they are; their running steps are
        abandoned."""
        self._stop_steps(vehicles)
        for vid, v in self.vehicles.items():
            if vehicles is not None and vid not in vehicles:
                continue
            if v.status == "active":
                v.status = "aborted"
            v.ground_speed = 0.0
            v.payload_on = None

    # -- the fleet boundary (fleet.Fleet): nothing to send, the simulator is here -----------------
    @property
    def failure(self) -> str | None:
        return None  # a simulated vehicle never reports a failure; an empty battery is not one

    async def dispatch(self) -> None:
        return None

    async def switch_plan(self, plan: PlanDocument, mission: Mission, vehicles: set[str] | None = None,
                          home: bool = False) -> None:
        self._switch(plan, mission, vehicles, home)

    async def hold(self, vehicles: set[str] | None = None) -> None:
        self.stop(vehicles)

    def drain_notices(self) -> list[dict[str, Any]]:
        return []

    def stopping(self) -> dict[str, str]:
        return {}  # a simulated vehicle stops at once

    def drain_alerts(self) -> list[dict[str, Any]]:
        return []  # a simulated vehicle never fails its part nor loses contact

    async def preflight(self) -> None:
        return None  # nothing to check before a simulated fleet starts

    async def emergency_abort(self, vehicles: set[str] | None = None) -> dict[str, str]:
        """The simulated vehicles stop where they are, as on a stop (there is no sea surface to reach)."""
        names = [vid for vid in self.vehicles if vehicles is None or vid in vehicles]
        self.stop(set(names))
        return {vid: "stopped where it is (simulated fleet)" for vid in names}

    def clocks(self) -> dict[str, dict[str, Any]]:
        return {}

    def battery_wh(self, vehicle: str) -> float:
        return self.vehicles[vehicle].battery

    def advance(self, target_t: float, deadline: float) -> None:
        """Step to `target_t` (whole steps), giving up at `time.perf_counter()` >= `deadline`."""
        n = 0
        while self.t + self.dt <= target_t + 1e-9 and not self.done:
            self.step()
            n += 1
            if n % 32 == 0 and time.perf_counter() > deadline:
                return

    # -- stepping ---------------------------------------------------------------------------
    @property
    def done(self) -> bool:
        return all(v.status != "active" for v in self.vehicles.values())

    def step(self, dt: float | None = None) -> None:
        dt = self.dt if dt is None else float(dt)
        t_end = self.t + dt
        for v in self.vehicles.values():
            if v.status == "active":
                self._advance(v, self.t, t_end)
        self.t = t_end

    def run(self, until_s: float = 7 * 86400.0) -> None:
        """As fast as possible, until every vehicle is done or `until_s`."""
        while not self.done and self.t < until_s:
            self.step()

    def drain_events(self) -> list[dict[str, Any]]:
        out, self.events = self.events, []
        return out

    def _event(self, kind: str, rec: StepRecord, t: float | None = None) -> None:
        self.events.append(ledger.step_event(kind, rec, self.t if t is None else t))

    def _start_maneuver(self, v: _Vehicle, t: float) -> None:
        man = v.man
        assert man is not None
        m = man.m
        nxt = v.queue[v.mi + 1].m if v.mi + 1 < len(v.queue) else None
        sea, rng = self.sea, v.rng
        v.gust = sea.gust(rng)
        ph: list[_Phase] = []
        x, y = v.x, v.y
        if isinstance(m, mv.ScheduledGoto) and m.role == "wait":
            ph.append(_Phase(WAIT, until=man.arrival or t, label="wait"))
        elif isinstance(m, mv.Goto | mv.ScheduledGoto):
            if isinstance(m, mv.ScheduledGoto) and man.arrival is not None:
                nominal = math.hypot(man.xy[0] - x, man.xy[1] - y) / v.speed
                depart = man.arrival - nominal / 0.5
                if depart > t:
                    ph.append(_Phase(WAIT, until=depart, label="wait"))
            ph.append(_Phase(VERT, depth=TRANSIT_DEPTH_M, moving=True, label="dive"))
            ph.append(_Phase(TRAVEL, wps=[man.xy], moving=True, label="transit",
                             deadline=man.arrival if isinstance(m, mv.ScheduledGoto) else None))
            if isinstance(nxt, mv.StationKeeping) and nxt.z <= 0.0:
                ph.append(_Phase(VERT, depth=0.0, moving=True, label="surface"))
        elif isinstance(m, mv.FollowPath):
            pts = list(man.pts)
            x0, y0 = pts[0] if pts else (x, y)
            alt = m.z if m.z_units == "ALTITUDE" else None
            ph.append(_Phase(VERT, depth=sea.working_depth(x0, y0, m.z, m.z_units), moving=True, label="dive"))
            leg = _Phase(TRAVEL, wps=pts, alt=alt, moving=True, survey=m.action == "survey",
                         label="survey" if m.action == "survey" else "transit")
            if pts and math.hypot(x0 - x, y0 - y) <= AT_POINT_M:
                leg.wi = 1  # already at the first point
            ph.append(leg)
        elif isinstance(m, mv.Loiter | mv.StationKeeping):
            if math.hypot(man.xy[0] - x, man.xy[1] - y) > AT_POINT_M:
                ph.append(_Phase(TRAVEL, wps=[man.xy], moving=True, label="transit"))
            px, py = man.xy
            ph.append(_Phase(VERT, depth=sea.working_depth(px, py, m.z, m.z_units), moving=True,
                             label="surface" if m.z <= 0 and m.z_units == "DEPTH" else "dive"))
            # DUNE's Loiter counts its duration only once on its circle: the run out to it comes first
            join = loiter_join_s(v.speed) if isinstance(m, mv.Loiter) else 0.0
            ph.append(_Phase(HOLD, left_s=join + m.duration_s + sea.timing_jitter_s(rng),
                             label="loiter" if isinstance(m, mv.Loiter) else "station"))
        elif isinstance(m, mv.PopUp):
            ph.append(_Phase(VERT, depth=0.0, moving=True, label="surface"))
            # keeping station at the surface lasts its duration (fixes come meanwhile); a bare
            # PopUp waits for its fix, as long as that takes
            hold = m.duration_s + sea.timing_jitter_s(rng) if m.wait_at_surface else sea.gps_fix_s(rng)
            ph.append(_Phase(HOLD, left_s=hold, label="gps-fix"))
            ph.append(_Phase(VERT, depth=sea.working_depth(v.x, v.y, m.z, m.z_units), moving=True, label="dive"))
        v.phases, v.pi = ph, 0
        v.payload_on = m.payload

    def _begin_phase(self, v: _Vehicle, t: float) -> None:
        """Bookkeeping when a phase (or a maneuver) begins: the step starts at its first phase that
        is not a wait for the schedule."""
        man = v.man
        if man is None:
            return
        rec = self.records.get(man.key)
        if rec is None or rec.status != "pending":
            return
        ph = v.phases[v.pi] if v.pi < len(v.phases) else None
        if ph is not None and ph.kind == WAIT:
            return
        rec.status = "running"
        rec.actual_start_s = t
        self._event("start", rec, t)

    def _end_maneuver(self, v: _Vehicle, t: float) -> None:
        man = v.man
        assert man is not None
        v.payload_on = None
        v.mi += 1
        v.phases, v.pi = [], 0
        nxt = v.man
        if nxt is not None and nxt.key == man.key:
            return
        rec = self.records.get(man.key)
        if rec is None:
            return
        if rec.status == "pending":  # nothing but zero-length phases
            rec.status = "running"
            rec.actual_start_s = t
            self._event("start", rec, t)
        if rec.status == "running":
            rec.status = "done"
            rec.actual_end_s = t
            self._event("end", rec, t)
            if rec.action in ("survey", "sample") and rec.task:
                v.held.add(rec.task)
            elif rec.action == "communicate" and rec.task and rec.task in v.held:
                v.held.discard(rec.task)
                v.delivered.add(rec.task)
                self.delivered_at.setdefault(rec.task, t)

    def _advance(self, v: _Vehicle, t: float, t_end: float) -> None:
        sea = self.sea
        guard = 0
        while t < t_end - 1e-9 and v.status == "active":
            guard += 1
            if guard > 100_000:  # pragma: no cover - a bug, not a state of the sea
                raise RuntimeError(f"simulator stuck on {v.id} at {t}")
            if v.pi >= len(v.phases):
                if v.phases or (v.man is not None and v.pi > 0):
                    self._end_maneuver(v, t)
                if v.man is None:
                    v.status = "done"
                    v.ground_speed = 0.0
                    return
                self._start_maneuver(v, t)
                self._begin_phase(v, t)
                if not v.phases:
                    self._end_maneuver(v, t)
                continue
            ph = v.phases[v.pi]
            avail = t_end - t
            used, finished, power = self._run_phase(v, ph, t, avail, sea)
            if power > 0.0 and used > 0.0:
                wh = power * used / 3600.0
                v.battery -= wh
                v.energy_used_wh += wh
                if v.battery <= 0.0:
                    v.battery = 0.0
                    self._battery_empty(v, t + used)
                    return
            t += used
            if finished:
                v.pi += 1
                if v.pi < len(v.phases):
                    self._begin_phase(v, t)

    def _battery_empty(self, v: _Vehicle, t: float) -> None:
        v.status = "battery_empty"
        v.ground_speed = 0.0
        v.payload_on = None
        for rec in self.records.values():
            if rec.vehicle != v.id:
                continue
            if rec.status == "running":
                rec.status = "abandoned"
                rec.actual_end_s = t
                self._event("abandoned", rec, t)
            elif rec.status == "pending":
                rec.status = "cancelled"
        self.events.append({"kind": "battery_empty", "vehicle": v.id, "actual_s": round(t, 3),
                            "sim_time_s": round(t, 3), "plan_id": self.plan.id})

    def _run_phase(self, v: _Vehicle, ph: _Phase, t: float, avail: float, sea: Sea) -> tuple[float, bool, float]:
        """Run `ph` for at most `avail` s: (time used, phase finished, mean power W)."""
        man = v.man
        pay_w = man.payload_w if man is not None and v.payload_on else 0.0
        kind = ph.kind
        if kind == WAIT:
            v.ground_speed = 0.0
            left = ph.until - t
            if left <= 0:
                return 0.0, True, 0.0
            used = min(avail, left)
            c = sea.current(v.x, v.y, t)
            rec = self.records.get(man.key) if man is not None else None
            if rec is not None and rec.status == "pending":
                rec.waited_s += used
            return used, used >= left - 1e-9, sea.current_power_w(v.move_w, v.speed, math.hypot(*c), moving=False)
        if kind == VERT:
            v.ground_speed = 0.0
            need = sea.vertical_s(v.depth, ph.depth)
            if need <= 1e-9:
                v.depth = ph.depth
                return 0.0, True, 0.0
            used = min(avail, need)
            frac = used / need
            v.depth += (ph.depth - v.depth) * frac
            if used >= need - 1e-9:
                v.depth = ph.depth
                return used, True, v.move_w + pay_w
            return used, False, v.move_w + pay_w
        if kind == HOLD:
            v.ground_speed = 0.0
            used = min(avail, ph.left_s)
            ph.left_s -= used
            c = sea.current(v.x, v.y, t)
            v.heading = (v.heading + 0.05 * used) % (2 * math.pi) if ph.label == "loiter" else v.heading
            return used, ph.left_s <= 1e-9, pay_w + sea.current_power_w(v.move_w, v.speed, math.hypot(*c),
                                                                        moving=False)
        # TRAVEL
        if ph.turn_left > 0.0:
            v.ground_speed = 0.0
            used = min(avail, ph.turn_left)
            ph.turn_left -= used
            return used, False, v.move_w + pay_w
        if ph.wi >= len(ph.wps):
            v.ground_speed = 0.0
            return 0.0, True, 0.0
        wx, wy = ph.wps[ph.wi]
        dx, dy = wx - v.x, wy - v.y
        dist = math.hypot(dx, dy)
        if dist < 1e-6:
            self._reach_waypoint(v, ph)
            return 0.0, ph.wi >= len(ph.wps) and ph.turn_left <= 0.0, 0.0
        ex, ey = dx / dist, dy / dist  # along track
        cu, cv = sea.current(v.x, v.y, t)
        cu += v.gust[0]
        cv += v.gust[1]
        c_par = cu * ex + cv * ey
        c_perp = -cu * ey + cv * ex  # left of track
        speed = v.speed
        if ph.deadline is not None:
            left_t = ph.deadline - t
            want = dist / left_t if left_t > 1e-3 else speed * 10
            need_w = math.hypot(want - c_par, c_perp)
            vw = min(speed, max(PACE_MIN_FRACTION * speed, need_w))
        else:
            vw = speed
        a2 = vw * vw - c_perp * c_perp
        a = math.sqrt(a2) if a2 > 0.0 else 0.0
        g = a + c_par
        if g < MIN_GROUND_MPS:
            g = MIN_GROUND_MPS
        # water velocity = a * along - c_perp * left; heading from it (compass)
        wvx = a * ex + c_perp * ey
        wvy = a * ey - c_perp * ex
        if wvx or wvy:
            v.heading = math.atan2(wvx, wvy) % (2 * math.pi)
        v.ground_speed = g
        need = dist / g
        used = avail if avail < need else need
        step = g * used
        if used >= need - 1e-9:
            v.x, v.y = wx, wy
            step = dist
        else:
            v.x += ex * step
            v.y += ey * step
        v.distance_m += step
        if ph.alt is not None:
            v.depth = sea.working_depth(v.x, v.y, ph.alt, "ALTITUDE")
        ratio = vw / speed
        power = v.move_w * ratio * ratio * ratio + pay_w + sea.current_power_w(
            v.move_w, speed, math.hypot(cu, cv), moving=True)
        if used >= need - 1e-9:
            self._reach_waypoint(v, ph)
            return used, ph.wi >= len(ph.wps) and ph.turn_left <= 0.0, power
        return used, False, power

    def _reach_waypoint(self, v: _Vehicle, ph: _Phase) -> None:
        i = ph.wi
        ph.wi += 1
        if ph.survey and 0 < i < len(ph.wps) - 1:
            ang = _angle_between(ph.wps[i - 1], ph.wps[i], ph.wps[i + 1])
            ph.turn_left = self.sea.turn_extra_s(ang, v.rng)

    # -- views --------------------------------------------------------------------------------
    def _current_record(self, v: _Vehicle) -> tuple[StepRecord | None, bool]:
        man = v.man
        if man is None or v.status != "active":
            return None, False
        rec = self.records.get(man.key)
        waiting = bool(v.phases) and v.pi < len(v.phases) and v.phases[v.pi].kind == WAIT
        return rec, waiting

    def vehicle_views(self) -> dict[str, dict[str, Any]]:
        out: dict[str, dict[str, Any]] = {}
        for vid, v in self.vehicles.items():
            lon, lat = self.frame.to_lonlat((v.x, v.y))
            rec, waiting = self._current_record(v)
            ph = v.phases[v.pi] if v.status == "active" and v.pi < len(v.phases) else None
            man = v.man
            out[vid] = {
                "position": [round(lon, 7), round(lat, 7)],
                "depth_m": round(v.depth, 2),
                "battery_wh": round(v.battery, 3),
                "action": ("wait" if waiting else rec.action) if rec is not None else None,
                "task": rec.task if rec is not None else None,
                "heading_deg": round(math.degrees(v.heading) % 360.0, 1),
                "speed_mps": round(v.ground_speed, 3),
                "step": rec.step if rec is not None else None,
                "maneuver": man.m.kind if (man is not None and v.status == "active") else None,
                "phase": ph.label if ph is not None else None,
                "payload_on": v.payload_on,
                "status": v.status,
                "holding": sorted(v.held),
                "delivered": sorted(v.delivered),
                "energy_used_wh": round(v.energy_used_wh, 3),
                "distance_m": round(v.distance_m, 1),
            }
        return out

    def delivered(self) -> set[str]:
        return set().union(*(v.delivered for v in self.vehicles.values())) if self.vehicles else set()

    def held(self) -> dict[str, set[str]]:
        return {vid: set(v.held) for vid, v in self.vehicles.items()}

    def lonlat(self, vehicle: str) -> tuple[float, float]:
        v = self.vehicles[vehicle]
        return self.frame.to_lonlat((v.x, v.y))

    def discrepancy(self) -> list[dict[str, Any]]:
        return discrepancy_table(r for r in self.records.values())

    # the ledger's arithmetic, over the simulator's own records, plans, clock and vehicle states
    def progress(self) -> dict[str, Any]:
        return ledger.progress(self.records, self.plans, self.delivered(), len(self.mission.tasks))

    def planned_makespan(self) -> float:
        return ledger.planned_makespan(self.records, self.plans)

    def actual_makespan(self) -> float:
        return ledger.actual_makespan(self.records)

    def predict(self, factors: dict[str, float] | None = None) -> dict[str, Any]:
        """Predicted end of every vehicle's part, scaling the remaining planned durations by
        `factors` (per action type; default 1). In a timed plan a step also waits for its start."""
        return ledger.predict(self.records, self.plans, self.t, self.vehicles,
                              lambda vid: self.vehicles[vid].status == "active", timed=self.timed, factors=factors)

    # -- restart ------------------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        """The whole state, JSON-able and exact (floats unrounded, every random stream's state):
        `restore` goes on from it as if the run had never stopped. The sea keeps no state (its
        field is a pure function of its seed) and each maneuver's queue is rebuilt from the plans."""
        return {
            "t": self.t,
            "timed": self.timed,
            "padding_s": self.padding_s,
            "plans": [dict(p) for p in self.plans],
            "records": [_record_state(r) for r in self.records.values()],
            "delivered_at": dict(self.delivered_at),
            "events": list(self.events),
            "vehicles": {vid: _vehicle_state(v) for vid, v in self.vehicles.items()},
        }

    def fold_in(self, messages: list[dict[str, Any]]) -> bool:
        """The messages after the snapshot are dropped: the restored run says them again, the same
        (its random streams are in the snapshot)."""
        return False

    @classmethod
    def restore(cls, snap: dict[str, Any], plans: list[tuple[PlanDocument, Mission]], *, sea: Sea | str,
                seed: int, dt: float = DEFAULT_DT_S) -> FleetSimulator:
        """The simulator `snapshot` saw, from it and the plans it had switched in, in order.
        ValueError when they do not fit each other."""
        switched = snap["plans"]
        if len(switched) != len(plans) or not plans:
            raise ValueError(f"the snapshot followed {len(switched)} plan(s); {len(plans)} given")
        first, rest = plans[0], plans[1:]
        sim = cls(first[0], first[1], sea=sea, seed=seed, timed=switched[0]["timed"],
                  padding_s=switched[0]["padding_s"], dt=dt)
        for entry, (plan, mission) in zip(switched[1:], rest, strict=True):
            # rebuilding each plan where it was switched in gives the maneuver queues they had
            sim.t, sim.timed, sim.padding_s = entry["offset_s"], entry["timed"], entry["padding_s"]
            given = entry.get("vehicles")
            sim._load(plan, mission, set(given) if given is not None else None, bool(entry.get("home")))
        sim.t, sim.timed, sim.padding_s = float(snap["t"]), bool(snap["timed"]), float(snap["padding_s"])
        sim.plans = [dict(p) for p in switched]
        sim.records = {}
        for d in snap["records"]:
            rec = StepRecord(**d)
            sim.records[(rec.plan_no, rec.step)] = rec
        sim.delivered_at = dict(snap["delivered_at"])
        sim.events = list(snap["events"])
        if set(snap["vehicles"]) != set(sim.vehicles):
            raise ValueError("the snapshot's vehicles are not the plan's")
        for vid, st in snap["vehicles"].items():
            _set_vehicle_state(sim.vehicles[vid], st)
        return sim


_PHASE_FIELDS = _Phase.__slots__
_VEHICLE_FIELDS = ("x", "y", "depth", "battery", "heading", "ground_speed", "mi", "pi", "status",
                   "energy_used_wh", "distance_m", "payload_on")


def _record_state(r: StepRecord) -> dict[str, Any]:
    return {k: getattr(r, k) for k in StepRecord.__dataclass_fields__}


def _vehicle_state(v: _Vehicle) -> dict[str, Any]:
    version, internal, gauss = v.rng.getstate()
    return {
        **{k: getattr(v, k) for k in _VEHICLE_FIELDS},
        "gust": list(v.gust), "held": sorted(v.held), "delivered": sorted(v.delivered),
        "phases": [{k: getattr(ph, k) for k in _PHASE_FIELDS} for ph in v.phases],
        "rng": [version, list(internal), gauss],
    }


def _set_vehicle_state(v: _Vehicle, st: dict[str, Any]) -> None:
    for k in _VEHICLE_FIELDS:
        setattr(v, k, st[k])
    v.gust = (st["gust"][0], st["gust"][1])
    v.held, v.delivered = set(st["held"]), set(st["delivered"])
    v.phases = []
    for d in st["phases"]:
        ph = _Phase(d["kind"])
        for k in _PHASE_FIELDS:
            setattr(ph, k, d[k])
        ph.wps = [(p[0], p[1]) for p in d["wps"]]
        v.phases.append(ph)
    version, internal, gauss = st["rng"]
    v.rng.setstate((version, tuple(internal), gauss))


def discrepancy_table(records: Any) -> list[dict[str, Any]]:
    """Per vehicle and action type: count, mean and standard deviation of actual minus planned
    duration over the steps done (the paper's Table I)."""
    groups: dict[tuple[str, str], list[float]] = {}
    for r in records:
        if isinstance(r, dict):
            r = StepRecord.from_dict(r)
        if r.status != "done" or r.actual_duration_s is None:
            continue
        groups.setdefault((r.vehicle, r.action), []).append(r.actual_duration_s - r.planned_duration_s)
    order = {"move": 0, "survey": 1, "sample": 2, "communicate": 3}
    out = []
    for (vid, action), xs in sorted(groups.items(), key=lambda kv: (kv[0][0], order.get(kv[0][1], 9))):
        n = len(xs)
        mean = sum(xs) / n
        std = math.sqrt(sum((x - mean) ** 2 for x in xs) / (n - 1)) if n > 1 else 0.0
        out.append({"vehicle": vid, "action": action, "count": n, "mean_s": round(mean, 3), "std_s": round(std, 3)})
    return out
