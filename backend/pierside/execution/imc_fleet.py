"""`ImcFleet`: an execution on vehicles running DUNE, followed from their IMC telemetry.

Each plan vehicle is bound to an IMC system by name (`FleetOptions.bindings`). `dispatch` puts on
board every busy vehicle its operational limits, its part of the plan (`imc_export.plan_specification`)
and a lost-comms plan, in its plan database, each read back (`imc_onboard`), then starts the part by
its id (PlanControl START); from then on `advance` folds in what the link received:

- PlanControlState `man_id` changes (the export's ids `NNN-s<step>-<role>` name the plan step):
  a step starts at its first maneuver and ends when a maneuver of another step starts or the
  plan completes (a move's PopUp belongs to the move). A step the vehicle passed through between
  two of our samples (shorter than the link's dedupe) is recorded as starting and ending there.
- the plan completed (PlanControlState READY/BLOCKED with last outcome SUCCESS after EXECUTING,
  or PlanControl "plan completed") -> that vehicle is done; every bound vehicle done -> `done`.
- PlanControl FAILURE for the plan, last outcome FAILURE, or op_mode ERROR while executing ->
  `failure`, in the vehicle's own words (its PlanControl info or VehicleState last_error).
- no datagram from a vehicle for `contact_lost_s` seconds of our clock -> notice `contact_lost` and an
  alert with its last position, its clock when last heard and how long ago (again every
  CONTACT_REALERT_S of silence), `contact_regained` when it is heard again; the execution goes on
  (DUNE runs its plan alone).
- every bound vehicle is followed until its own part ended (completed, failed, stopped), whatever
  the others do: a failed part is an alert at once (`drain_alerts`), `failure` says the first, and
  `done` waits for every part.

Fleet time: the vehicles' own clocks, never ours. Each vehicle's t = 0 (`_Bound.t0`) is the
timestamp of its own answer that it took its part (PlanControl SUCCESS "plan loaded"; when that
answer was lost, its first PlanControlState running the plan); a timed plan's is the origin its
absolute times were written from: the vehicle's clock when the START went out, read from its
messages (`ImcSystemState.vehicle_now`: its newest stamp moved on at its measured rate), and its
ScheduledGoto arrivals are that clock plus the plan's seconds. A step starts and ends at the
timestamp of the vehicle's message that says so, minus its t0; `t` is the furthest any bound
vehicle's clock has gone since its t0. `time_scale` is not used (a real vehicle's clock runs x1, a
simulated DUNE's at its --mult: either way its timestamps say it); only a snapshot written before
the vehicles' clocks were kept (no t0) is still followed by wall seconds times its time_scale.
Battery: FuelLevel (percent of the mission's battery_wh) when the vehicle
sends it, else the plan's energy model: energy_wh of the steps done, pro rata of the running one.
Payload settings whose entity label the vehicle does not list (EntityList) are kept in the plan
(DUNE only warns "entity label ... not found" and runs the maneuver) and said before dispatch as
an `entity_missing` notice.

Restart: `snapshot()` keeps the dispatch wall time, the bindings, the records, what each vehicle
holds and delivered and its last step; `restore()` does not dispatch again: it follows the link's
events from the start of the (new) link, matching the vehicles' plan_id to the exported ids.
"""

from __future__ import annotations

import asyncio
import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from ..core.geo import distance_m
from ..models.execution import PreflightReport
from ..models.mission import Mission
from ..models.plan import PlanDocument
from . import imc_export, imc_onboard, ledger
from . import maneuvers as mv
from . import preflight as pf
from .fleet import BindingError, DispatchError, FleetKind, FleetOptions
from .imc_link import ImcLink, LinkEvent
from .simulator import StepRecord, discrepancy_table

CONTACT_LOST_S = 10.0  # seconds of our clock without a datagram (DUNE sends tens per second)
CONTACT_REALERT_S = 60.0  # a lost contact is said again as an alert every minute it lasts
ABORT_DEADLINE_S = 5.0
DISPATCH_DEADLINE_S = 15.0
STOP_DEADLINE_S = 6.0
ENTITY_WAIT_S = 2.0
FAIL_WORDS_WAIT_S = 1.5  # wall seconds an outcome FAILURE waits for the vehicle's words
_MAN_ID = re.compile(r"^\d+-s(\d+)-([a-z]+)$")


def step_of(man_id: str) -> int | None:
    """The plan step a maneuver id of the export names ('007-s12-survey' -> 12)."""
    m = _MAN_ID.match(man_id or "")
    return int(m.group(1)) if m else None


@dataclass
class _Bound:
    vehicle: str
    system: str
    imc_id: int | None = None
    plan_id: str = ""  # the exported plan id of the current plan ("" when it has no steps)
    status: str = "idle"  # idle | active | done | failed | aborted
    current: tuple[int, int] | None = None
    man_id: str = ""
    seen_executing: bool = False
    restored: bool = False
    order: list[int] = field(default_factory=list)  # the vehicle's steps in execution order
    mans: dict[str, mv.Maneuver] = field(default_factory=dict)
    held: set[str] = field(default_factory=set)
    delivered: set[str] = field(default_factory=set)
    distance_m: float = 0.0
    last_pos: tuple[float, float] | None = None
    contact_lost: bool = False
    words: str = ""
    failing: tuple[float, float] | None = None  # (fleet t, monotonic) of an outcome FAILURE awaiting its words
    t0: float | None = None  # the vehicle's clock when it took its part: t = 0 of its part
    contact_alerts: int = 0


class ImcFleet:
    kind: FleetKind = "imc"

    def __init__(self, plan: PlanDocument, mission: Mission, options: FleetOptions, link: ImcLink,
                 clock: Callable[[], float] = time.time, *, contact_lost_s: float = CONTACT_LOST_S,
                 dispatch_deadline_s: float = DISPATCH_DEADLINE_S, check: bool = True) -> None:
        if not (options.time_scale > 0 and math.isfinite(options.time_scale)):
            raise ValueError("time_scale must be a positive number (the vehicles' time multiplier)")
        self.options = options
        self.link = link
        self.clock = clock
        self.time_scale = float(options.time_scale)
        self.contact_lost_s = float(contact_lost_s)
        self.dispatch_deadline_s = float(dispatch_deadline_s)
        self.dispatch_wall: float | None = None
        self.records: dict[tuple[int, int], StepRecord] = {}
        self.plans: list[dict[str, Any]] = []
        self.delivered_at: dict[str, float] = {}
        self._energy: dict[tuple[int, int], float] = {}
        self._events: list[dict[str, Any]] = []
        self._notices: list[dict[str, Any]] = []
        self._alerts: list[dict[str, Any]] = []
        self._failure: str | None = None
        self._stopping: dict[str, str] = {}  # vehicle -> its STOP not acknowledged (yet)
        self._t = 0.0
        self._seq = link.last_seq
        self.bound: dict[str, _Bound] = {vid: _Bound(vehicle=vid, system=sysname)
                                         for vid, sysname in options.bindings.items()}
        self.plan = plan
        self.mission = mission
        self._load(plan, mission)
        if check:
            self._check_bindings(plan, mission, allowed_plan_ids=set())

    # -- plans --------------------------------------------------------------------------------
    def _load(self, plan: PlanDocument, mission: Mission, vehicles: set[str] | None = None,
              home: bool = False) -> None:
        """Switch `plan` in for `vehicles` (all when None; the others go on with their parts). A
        `home` plan is one vehicle's way home: the fleet's plan and mission stay the ones before."""
        no = len(self.plans)
        offset = self._t
        self.plans.append({"plan_id": plan.id, "mission_id": plan.mission_id, "offset_s": round(offset, 3),
                           "timed": self.options.timed, "padding_s": self.options.padding_s,
                           "vehicles": sorted(vehicles) if vehicles is not None else None, "home": home})
        if not home:
            self.plan, self.mission = plan, mission
        schedule = mv.padded_schedule(plan, self.options.padding_s) if self.options.timed else None
        for i, s in enumerate(plan.steps):
            if vehicles is not None and s.vehicle not in vehicles:
                continue
            start = schedule[i] if schedule is not None else float(s.start_s)
            self.records[(no, i)] = StepRecord(plan_no=no, plan_id=plan.id, step=i, vehicle=s.vehicle,
                                               action=s.action, task=s.task, planned_start_s=offset + start,
                                               planned_duration_s=float(s.duration_s))
            self._energy[(no, i)] = float(s.energy_wh)
        busy = {s.vehicle for s in plan.steps}
        for vid, b in self.bound.items():
            if vehicles is not None and vid not in vehicles:
                continue
            b.current, b.man_id, b.seen_executing, b.restored = None, "", False, False
            b.words, b.failing = "", None
            if vid in busy:
                mans = mv.vehicle_maneuvers(plan, mission, vid, timed=self.options.timed,
                                            padding_s=self.options.padding_s, schedule=schedule)
                b.mans = {m.man_id: m for m in mans}
                b.order = [i for i, _ in mv.vehicle_steps(plan, vid)]
                b.plan_id = imc_export.plan_id_for(plan, vid)
                if b.status not in ("failed",):
                    b.status = "idle"
            else:
                b.mans, b.order, b.plan_id = {}, [], ""
                if b.status in ("idle", "active"):
                    b.status = "done"

    def _check_bindings(self, plan: PlanDocument, mission: Mission, allowed_plan_ids: set[str]) -> None:
        ids = {v.id for v in mission.vehicles}
        for vid in self.options.bindings:
            if vid not in ids:
                raise BindingError(vid, f"{vid} is not a vehicle of the mission", conflict=False)
        seen: dict[str, str] = {}
        for vid, sysname in self.options.bindings.items():
            if not isinstance(sysname, str) or not sysname:
                raise BindingError(vid, f"{vid} is bound to no system", conflict=False)
            if sysname in seen:
                raise BindingError(vid, f"{vid} and {seen[sysname]} are both bound to {sysname}", conflict=False)
            seen[sysname] = vid
        for vid in sorted({s.vehicle for s in plan.steps}):
            sysname = self.options.bindings.get(vid)
            if sysname is None:
                raise BindingError(vid, f"plan vehicle {vid} is not bound to an IMC system", conflict=False)
            s = self.link.system_named(sysname)
            if s is None or s.last_heard_s() > self.contact_lost_s:
                raise BindingError(vid, f"{sysname} (bound to {vid}) is not heard", conflict=True)
            if s.plan.state in ("EXECUTING", "INITIALIZING") and s.plan.plan_id not in allowed_plan_ids:
                raise BindingError(vid, f"{sysname} (bound to {vid}) is running another plan "
                                        f"({s.plan.plan_id or 'unnamed'})", conflict=True)
            self.bound[vid].imc_id = s.imc_id

    # -- the Fleet protocol --------------------------------------------------------------------
    @property
    def t(self) -> float:
        return self._t

    @property
    def done(self) -> bool:
        if self.dispatch_wall is None:
            return False
        return all(b.status in ("done", "failed", "aborted") for b in self.bound.values())

    @property
    def failure(self) -> str | None:
        return self._failure

    async def dispatch(self) -> None:
        self._check_bindings(self.plan, self.mission, allowed_plan_ids=set())
        if self.dispatch_wall is None:
            self.dispatch_wall = self.clock()
        await self._send_plan(self.plan, self.mission)

    async def _send_plan(self, plan: PlanDocument, mission: Mission, only: set[str] | None = None) -> None:
        """Every busy vehicle's START at once (of `only`, when given: the others go on with their
        parts); all or nothing: when one refuses or does not answer, every other one that took its
        part, or may have taken it late, is stopped again."""
        busy = [self.bound[vid] for vid in sorted(b.vehicle for b in self.bound.values()
                                                  if b.plan_id and (only is None or b.vehicle in only))]
        for b in busy:
            await self._check_entities(b)
        # each vehicle's clock as its spec is built, from its own timestamps: its plan's t = 0 (a timed
        # plan's absolute times are in that clock). Built in a thread: a survey's maneuvers take ~0.2 s a
        # vehicle here, seconds on a loaded machine, while the loop folds in what the vehicles say
        systems = {b.vehicle: self.link.system_named(b.system) for b in busy}
        at: dict[str, float] = {}
        onboard: dict[str, imc_onboard.Onboard] = {}

        def build() -> dict[str, Any]:
            chart = imc_onboard.chart_of(mission)  # limits and lost-comms points first: the clocks read after
            for b in busy:
                s = systems[b.vehicle]
                onboard[b.vehicle] = imc_onboard.prepare(plan, mission, b.vehicle, list(b.mans.values()),
                                                         s.position if s is not None else None, chart)
            out = {}
            for b in busy:
                s = systems[b.vehicle]
                now = s.vehicle_now() if s is not None else None
                at[b.vehicle] = now if now is not None else self.clock()
                out[b.vehicle] = imc_export.plan_specification(plan, mission, b.vehicle, timed=self.options.timed,
                                                               padding_s=self.options.padding_s,
                                                               dispatch_at=at[b.vehicle])
            return out

        specs = await asyncio.to_thread(build)
        await self._load_onboard(busy, specs, onboard)
        # started from its plan database by id: the vehicle runs what it holds (and NEPTUS sees it there)
        results = await asyncio.gather(*(self.link.start_plan_by_id(b.system, specs[b.vehicle].plan_id,
                                                                    deadline_s=self.dispatch_deadline_s)
                                         for b in busy))
        refused = [(b, res) for b, res in zip(busy, results, strict=True) if not res.ok]
        if not refused:
            for b, res in zip(busy, results, strict=True):
                b.status = "active"
                if b.t0 is None:  # its clock since its t0 is the execution's time, from now on
                    # t = 0 of its part: when it took the plan, by its own answer's timestamp (a START
                    # sent again, or answered late by a busy DUNE, starts it then, not when we sent it);
                    # a timed plan's is the origin its absolute times were written from
                    took = res.vehicle_ts if res.vehicle_ts is not None and not self.options.timed else at[b.vehicle]
                    b.t0 = took - self._t
                self._notice("dispatched", b, f"{b.plan_id}: {res.info}")
            return
        for b, res in refused:
            self._notice("dispatch_failed", b, res.info)
        # a vehicle that answered FAILURE has nothing to stop; one that did not answer may run it late
        to_stop = [b for b, res in zip(busy, results, strict=True) if res.ok or not res.answered]
        stops = await asyncio.gather(*(self.link.stop_plan(b.system, b.plan_id, deadline_s=STOP_DEADLINE_S)
                                       for b in to_stop))
        unstopped = [b.system for b, res in zip(to_stop, stops, strict=True) if not res.ok]
        for b in to_stop:
            b.status = "aborted"
        sent = {b.vehicle for b in busy}
        ledger.stop_steps([r for r in self.records.values() if r.vehicle in sent], self._t, self._events)
        b, res = refused[0]
        why = res.info
        if unstopped:
            why += f"; STOP was not acknowledged by {', '.join(unstopped)}: it may still run its part"
        raise DispatchError(b.vehicle, why, b.system)

    async def _load_onboard(self, busy: list[_Bound], specs: dict[str, Any],
                            onboard: dict[str, imc_onboard.Onboard]) -> None:
        """Each vehicle's limits and plans put on board (`imc_onboard.load`), all at once, each said in
        an `onboard` notice; one that fails is a DispatchError naming it and the step, before any
        START (so nothing runs that would have to be stopped)."""
        errors = await asyncio.gather(*(imc_onboard.load(self.link, b.system, specs[b.vehicle], onboard[b.vehicle])
                                        for b in busy))
        for b, err in zip(busy, errors, strict=True):
            if err is None:
                ob = onboard[b.vehicle]
                self._notices.append({"kind": "onboard", "vehicle": b.vehicle, "system": b.system,
                                      "message": imc_onboard.summary(ob, b.plan_id), "t_s": round(self._t, 3),
                                      "onboard": imc_onboard.view(ob, b.plan_id)})
        failed = [(b, err) for b, err in zip(busy, errors, strict=True) if err is not None]
        if not failed:
            return
        for b, err in failed:
            self._notice("dispatch_failed", b, err)
        sent = {b.vehicle for b in busy}
        ledger.stop_steps([r for r in self.records.values() if r.vehicle in sent], self._t, self._events)
        b, err = failed[0]
        raise DispatchError(b.vehicle, err, b.system)

    async def _check_entities(self, b: _Bound) -> None:
        labels = sorted({st.entity for m in b.mans.values() for st in (*m.start_settings, *m.end_settings)})
        s = self.link.system_named(b.system)
        if not labels or s is None:
            return
        if s.entities is None:
            self.link.query_entities(s)
            end = time.monotonic() + ENTITY_WAIT_S
            while s.entities is None and time.monotonic() < end:
                await asyncio.sleep(0.1)
        if s.entities is None:
            self._notice("entity_missing", b, f"{b.system} did not say its entities (EntityList): the payload "
                                              f"labels {', '.join(labels)} could not be checked")
            return
        missing = [x for x in labels if x not in s.entities]
        if missing:
            self._notice("entity_missing", b, f"{b.system} has no entity {', '.join(missing)}: the plan still "
                                              "switches it, DUNE only warns 'entity label not found' and runs "
                                              "the maneuvers without that payload")

    def advance(self, target_t: float, deadline: float) -> None:
        """Fold in the telemetry received; `t` follows the wall clock (target_t and deadline are not
        needed: there is nothing to compute ahead)."""
        if self.dispatch_wall is None:
            return
        self._t = max(self._t, self._clock_t())
        for ev in self.link.events_since(self._seq):
            self._seq = ev.seq
            for b in self.bound.values():
                if b.imc_id == ev.imc_id and b.status == "active":
                    self._on_event(b, ev)
        now = time.monotonic()
        for b in self.bound.values():
            if b.imc_id is None and b.status == "active":  # restored before the link heard it again
                found = self.link.system_named(b.system)
                b.imc_id = found.imc_id if found is not None else None
            s = self.link.systems.get(b.imc_id) if b.imc_id is not None else None
            if b.failing is not None and b.status == "active" and now - b.failing[1] > FAIL_WORDS_WAIT_S:
                self._fail(b, b.failing[0], (s.last_error if s is not None else None) or "plan failed")
            if s is None or b.status != "active":
                continue
            if s.position is not None:
                if b.last_pos is not None:
                    b.distance_m += distance_m(b.last_pos, s.position)
                b.last_pos = s.position
            silent = s.last_heard_s(now)
            if silent > self.contact_lost_s and not b.contact_lost:
                b.contact_lost = True
                self._notice("contact_lost", b, f"no IMC from {b.system} for {silent:.0f} s")
            elif silent <= self.contact_lost_s and b.contact_lost:
                b.contact_lost = False
                b.contact_alerts = 0
                self._notice("contact_regained", b, f"{b.system} heard again after {silent:.0f} s")
            if b.contact_lost:
                level = 1 + int((silent - self.contact_lost_s) // CONTACT_REALERT_S)
                if level > b.contact_alerts:
                    b.contact_alerts = level
                    self._contact_alert(b, s, silent)

    def _clock_t(self) -> float:
        """The execution's time: the furthest a bound vehicle's clock went since its t0 (a snapshot of
        before the vehicles' clocks were kept: wall seconds times its time_scale)."""
        clocks = [s.clock_ts - b.t0 for b in self.bound.values() if b.t0 is not None and b.imc_id is not None
                  and (s := self.link.systems.get(b.imc_id)) is not None and s.clock_ts is not None]
        if clocks:
            return max(clocks)
        if any(b.t0 is not None for b in self.bound.values()) or self.dispatch_wall is None:
            return self._t
        return (self.clock() - self.dispatch_wall) * self.time_scale

    def _ev_t(self, ev: LinkEvent, b: _Bound) -> float:
        """When the event happened: its message's timestamp in the vehicle's clock, since its t0."""
        assert self.dispatch_wall is not None
        if b.t0 is not None and ev.ts > 0:
            return min(self._t, max(0.0, ev.ts - b.t0))
        return min(self._t, max(0.0, (ev.wall - self.dispatch_wall) * self.time_scale))

    def _contact_alert(self, b: _Bound, s: Any, silent: float) -> None:
        pos = b.last_pos or s.position
        where = f"at [{pos[0]:.6f}, {pos[1]:.6f}]" if pos is not None else "at no known position"
        when = ""
        if s.clock_ts is not None and b.t0 is not None:
            when = f" (t = {s.clock_ts - b.t0:.0f} s of its clock)"
        self._alerts.append({"vehicle": b.vehicle, "threshold_s": self.contact_lost_s,
                             "message": f"contact lost with {b.vehicle} ({b.system}): last heard {silent:.0f} s ago"
                                        f"{when}, {where}; its part goes on alone"})

    def _on_event(self, b: _Bound, ev: LinkEvent) -> None:
        d, te = ev.data, self._ev_t(ev, b)
        if ev.kind == "vehicle_state":
            if d["last_error"]:
                b.words = d["last_error"]
                if b.failing is not None:
                    self._fail(b, b.failing[0], b.words)
            if d["op_mode"] == "ERROR":
                self._notice("vehicle_error", b, d["last_error"] or "op mode ERROR")
                if b.seen_executing:
                    self._fail(b, te, d["last_error"] or "op mode ERROR")
            return
        if ev.kind == "plan_control":
            # only a START's answers speak of the plan's outcome: the answer to our STOP of a plan
            # that had just ended is FAILURE "no plan is running, request ignored" (seen on DUNE
            # at a replan), with no plan id
            if d.get("op") != "START" or (d["plan_id"] and d["plan_id"] != b.plan_id):
                return
            if d["type"] == "FAILURE":
                self._fail(b, te, d["info"] or "plan failed")
            elif d["type"] == "SUCCESS" and d["info"] == "plan completed":
                self._complete(b, te)
            return
        # plan_state
        if d["plan_id"] != b.plan_id:
            if d["state"] == "EXECUTING" and d["plan_id"] and b.seen_executing:
                self._fail(b, te, f"{b.system} runs another plan ({d['plan_id']})")
            return
        if d["state"] == "EXECUTING" and d["man_id"]:
            b.seen_executing = True
            self._on_maneuver(b, d["man_id"], te)
        elif d["state"] in ("READY", "BLOCKED") and (b.seen_executing or b.restored):
            if d["outcome"] == "SUCCESS":
                self._complete(b, te)
            elif d["outcome"] == "FAILURE":
                if b.words:
                    self._fail(b, te, b.words)
                elif b.failing is None:  # its words (VehicleState, PlanControl) may come a moment later
                    b.failing = (te, time.monotonic())

    def _on_maneuver(self, b: _Bound, man_id: str, te: float) -> None:
        step = step_of(man_id)
        if step is None or step not in b.order:
            return
        no = ledger.part_of(self.plans, b.vehicle)  # its part: a way home is a plan of its own
        key = (no, step)
        b.man_id = man_id
        if b.current == key:
            return
        cur_i = b.order.index(b.current[1]) if b.current is not None and b.current[1] in b.order else -1
        if b.current is not None:
            self._finish(b, b.current, te)
        for i in b.order[cur_i + 1:b.order.index(step)]:  # passed through between two samples
            self._start(b, (no, i), te)
            self._finish(b, (no, i), te)
        self._start(b, key, te)
        b.current = key

    def _start(self, b: _Bound, key: tuple[int, int], te: float) -> None:
        rec = self.records.get(key)
        if rec is not None and rec.status == "pending":
            rec.status, rec.actual_start_s = "running", te
            self._events.append(ledger.step_event("start", rec, te))

    def _finish(self, b: _Bound, key: tuple[int, int], te: float) -> None:
        rec = self.records.get(key)
        if rec is None or rec.status != "running":
            return
        rec.status, rec.actual_end_s = "done", te
        self._events.append(ledger.step_event("end", rec, te))
        if rec.action in ("survey", "sample") and rec.task:
            b.held.add(rec.task)
        elif rec.action == "communicate" and rec.task and rec.task in b.held:
            # the communicate of a task delivers that task's data, as in the simulator
            b.held.discard(rec.task)
            b.delivered.add(rec.task)
            self.delivered_at.setdefault(rec.task, te)

    def _complete(self, b: _Bound, te: float) -> None:
        if b.status != "active":
            return
        no = ledger.part_of(self.plans, b.vehicle)
        cur_i = b.order.index(b.current[1]) if b.current is not None and b.current[1] in b.order else -1
        if b.current is not None:
            self._finish(b, b.current, te)
        for i in b.order[cur_i + 1:]:
            self._start(b, (no, i), te)
            self._finish(b, (no, i), te)
        b.current, b.status = None, "done"
        self._notice("plan_completed", b, f"{b.plan_id}: plan completed")

    def _fail(self, b: _Bound, te: float, words: str) -> None:
        b.failing = None
        if b.status != "active":
            return
        ledger.stop_steps([r for r in self.records.values() if r.vehicle == b.vehicle], te, self._events)
        b.current, b.status = None, "failed"
        if self._failure is None:
            self._failure = f"{b.vehicle} ({b.system}): {words}"
        self._notice("plan_failed", b, words)
        others = [x.vehicle for x in self.bound.values() if x.status in ("active", "idle") and x is not b]
        self._alerts.append({"vehicle": b.vehicle, "threshold_s": 0.0,
                             "message": f"{b.vehicle} ({b.system}) failed its part: {words}"
                                        + (f"; {', '.join(sorted(others))} followed to the end of "
                                           + ("its part" if len(others) == 1 else "their parts") if others else "")})

    def _notice(self, kind: str, b: _Bound, message: str) -> None:
        self._notices.append({"kind": kind, "vehicle": b.vehicle, "system": b.system, "message": message,
                              "t_s": round(self._t, 3)})

    def drain_events(self) -> list[dict[str, Any]]:
        out, self._events = self._events, []
        return out

    def drain_notices(self) -> list[dict[str, Any]]:
        out, self._notices = self._notices, []
        return out

    def drain_alerts(self) -> list[dict[str, Any]]:
        """Alerts the operator must see at once: a failed part, a contact lost past the threshold
        ({vehicle, message, threshold_s})."""
        out, self._alerts = self._alerts, []
        return out

    async def preflight(self) -> PreflightReport:
        """The pre-flight checklist of this fleet's plan and bindings (`preflight.check`), with the
        entity labels of the maneuvers built already."""
        labels = {b.vehicle: sorted({st.entity for m in b.mans.values() for st in (*m.start_settings, *m.end_settings)})
                  for b in self.bound.values() if b.plan_id}
        return await pf.check(self.plan, self.mission, self.options, self.link, labels=labels)

    def clocks(self) -> dict[str, dict[str, Any]]:
        """Each bound vehicle's clock: its rate and offset against ours, its t0, its time since."""
        out: dict[str, dict[str, Any]] = {}
        for vid, b in self.bound.items():
            s = self.link.systems.get(b.imc_id) if b.imc_id is not None else None
            rate = s.clock_rate if s is not None else None
            out[vid] = {"system": b.system, "rate": round(rate, 4) if rate is not None else None,
                        "offset_s": round(s.clock_offset_s, 3) if s is not None and s.clock_offset_s is not None
                        else None,
                        "dispatched_at": round(b.t0, 3) if b.t0 is not None else None,
                        "t_s": round(s.clock_ts - b.t0, 3) if s is not None and s.clock_ts is not None
                        and b.t0 is not None else None}
        return out

    async def switch_plan(self, plan: PlanDocument, mission: Mission, vehicles: set[str] | None = None,
                          home: bool = False) -> None:
        """Stop the running parts of `vehicles` (all when None; the others go on with theirs, their
        telemetry followed throughout), then send them the new plan (new exported plan ids). A `home`
        plan is one vehicle's way home: the fleet's plan stays the one before. Bindings that do not fit
        raise BindingError before anything is sent; a refusal raises DispatchError and leaves the
        vehicles it was for stopped."""
        old_ids = {b.plan_id for b in self.bound.values() if b.plan_id}
        self._check_bindings(plan, mission, allowed_plan_ids=old_ids)
        targets = [b for b in self.bound.values() if vehicles is None or b.vehicle in vehicles]
        running = [b for b in targets if b.status == "active"]
        for b in running:  # no longer followed on the old part: its STOP's outcome is not a failure
            b.status = "idle"
        names = {b.vehicle for b in targets}
        ledger.stop_steps([r for r in self.records.values() if r.vehicle in names], self._t, self._events)
        await asyncio.gather(*(self.link.stop_plan(b.system, b.plan_id, deadline_s=STOP_DEADLINE_S) for b in running))
        self._load(plan, mission, vehicles, home)
        try:
            await self._send_plan(plan, mission, only=vehicles)
        except DispatchError:
            for b in targets:  # what refused runs nothing of this execution's: its part has ended
                if b.status == "idle":
                    b.status = "aborted"
            raise

    async def hold(self, vehicles: set[str] | None = None) -> None:
        """Stop: PlanControl STOP to the named vehicles (all when None), all at once. Their parts end
        in the records before the STOPs go (nothing they say of that plan is followed after); `stopping`
        says which have not acknowledged yet, and keeps one that never did."""
        targets = [b for b in self.bound.values() if (vehicles is None or b.vehicle in vehicles)
                   and b.status == "active"]
        for b in targets:
            ledger.stop_steps([r for r in self.records.values() if r.vehicle == b.vehicle], self._t, self._events)
            b.current, b.status = None, "aborted"
            self._stopping[b.vehicle] = f"STOP sent to {b.system}, not acknowledged yet"
        results = await asyncio.gather(*(self.link.stop_plan(b.system, b.plan_id, deadline_s=STOP_DEADLINE_S)
                                         for b in targets))
        for b, res in zip(targets, results, strict=True):
            if res.ok:
                self._stopping.pop(b.vehicle, None)
            else:
                self._stopping[b.vehicle] = (f"STOP not acknowledged by {b.system} ({res.info}): it may still "
                                             "run its part")
                self._notice("vehicle_error", b, f"STOP: {res.info}")

    def stopping(self) -> dict[str, str]:
        """Stops not acknowledged (vehicle -> words); one seen out of EXECUTING since is stopped."""
        for vid in list(self._stopping):
            b = self.bound[vid]
            s = self.link.systems.get(b.imc_id) if b.imc_id is not None else None
            if s is not None and not (s.plan.state in ("EXECUTING", "INITIALIZING") and s.plan.plan_id == b.plan_id):
                del self._stopping[vid]
        return dict(self._stopping)

    async def emergency_abort(self, vehicles: set[str] | None = None) -> dict[str, str]:
        """The emergency: IMC `Abort` to each named bound vehicle (all when None), whatever its part's
        state (DUNE stops, goes to ERROR then SERVICE and surfaces); its part ends `aborted` at once, so
        the FAILURE DUNE answers the plan with is not taken as the part's failure. Returns, per vehicle,
        what came of it in words (the vehicle's own when it said so)."""
        named = [b for b in self.bound.values() if vehicles is None or b.vehicle in vehicles]
        for b in named:
            if b.status == "active":
                ledger.stop_steps([r for r in self.records.values() if r.vehicle == b.vehicle], self._t,
                                  self._events)
                b.current, b.status, b.failing = None, "aborted", None
            elif b.status == "idle":
                b.status = "aborted"
        results = await asyncio.gather(*(self.link.abort(b.system, deadline_s=ABORT_DEADLINE_S) for b in named))
        out: dict[str, str] = {}
        for b, res in zip(named, results, strict=True):
            if res.taken:
                out[b.vehicle] = f"Abort taken by {b.system}: {res.info}"
            else:
                out[b.vehicle] = f"Abort sent to {b.system}, not confirmed: {res.info}"
                self._notice("vehicle_error", b, f"Abort: {res.info}")
        return out

    # -- views ----------------------------------------------------------------------------------
    def _energy_used(self, vid: str) -> float:
        wh = 0.0
        for key, r in self.records.items():
            if r.vehicle != vid:
                continue
            e = self._energy.get(key, 0.0)
            if r.status == "done":
                wh += e
            elif r.status in ("running", "abandoned") and r.actual_start_s is not None:
                end = self._t if r.status == "running" else (r.actual_end_s or self._t)
                frac = (end - r.actual_start_s) / r.planned_duration_s if r.planned_duration_s > 0 else 1.0
                wh += e * min(1.0, max(0.0, frac))
        return wh

    def battery_wh(self, vehicle: str) -> float:
        v = self.mission.vehicle(vehicle)
        b = self.bound.get(vehicle)
        s = self.link.systems.get(b.imc_id) if b is not None and b.imc_id is not None else None
        if s is not None and s.fuel_pct is not None:
            return max(0.0, float(v.battery_wh) * s.fuel_pct / 100.0)
        return max(0.0, float(v.battery_wh) - self._energy_used(vehicle))

    def lonlat(self, vehicle: str) -> tuple[float, float]:
        b = self.bound.get(vehicle)
        s = self.link.systems.get(b.imc_id) if b is not None and b.imc_id is not None else None
        if s is not None and s.position is not None:
            return (s.position[0], s.position[1])
        if b is not None and b.last_pos is not None:
            return b.last_pos
        start = self.mission.vehicle(vehicle).start
        return (float(start[0]), float(start[1]))

    def vehicle_views(self) -> dict[str, dict[str, Any]]:
        out: dict[str, dict[str, Any]] = {}
        now = time.monotonic()
        for v in self.mission.vehicles:
            b = self.bound.get(v.id)
            s = self.link.systems.get(b.imc_id) if b is not None and b.imc_id is not None else None
            rec = self.records.get(b.current) if b is not None and b.current is not None else None
            man = b.mans.get(b.man_id) if b is not None and rec is not None else None
            lon, lat = self.lonlat(v.id)
            out[v.id] = {
                "position": [round(lon, 7), round(lat, 7)],
                "depth_m": s.depth_m if s is not None and s.depth_m is not None else 0.0,
                "battery_wh": round(self.battery_wh(v.id), 3),
                "action": rec.action if rec is not None else None,
                "task": rec.task if rec is not None else None,
                "heading_deg": s.heading_deg if s is not None and s.heading_deg is not None else 0.0,
                "speed_mps": s.speed_mps if s is not None and s.speed_mps is not None else 0.0,
                "step": rec.step if rec is not None else None,
                "maneuver": man.kind if man is not None else None,
                "phase": b.man_id if b is not None and rec is not None else None,
                "payload_on": man.payload if man is not None else None,
                "status": b.status if b is not None else "idle",
                "holding": sorted(b.held) if b is not None else [],
                "delivered": sorted(b.delivered) if b is not None else [],
                "energy_used_wh": round(self._energy_used(v.id), 3),
                "distance_m": round(b.distance_m, 1) if b is not None else 0.0,
                "system": b.system if b is not None else None,
                "op_mode": s.op_mode if s is not None else None,
                "plan_state": s.plan.state if s is not None else None,
                "last_heard_s": round(s.last_heard_s(now), 1) if s is not None else None,
                "altitude_m": s.altitude_m if s is not None else None,
            }
        return out

    def delivered(self) -> set[str]:
        return set().union(*(b.delivered for b in self.bound.values())) if self.bound else set()

    def held(self) -> dict[str, set[str]]:
        return {v.id: set(self.bound[v.id].held) if v.id in self.bound else set() for v in self.mission.vehicles}

    def discrepancy(self) -> list[dict[str, Any]]:
        return discrepancy_table(self.records.values())

    def progress(self) -> dict[str, Any]:
        return ledger.progress(self.records, self.plans, self.delivered(), len(self.mission.tasks))

    def planned_makespan(self) -> float:
        return ledger.planned_makespan(self.records, self.plans)

    def actual_makespan(self) -> float:
        return ledger.actual_makespan(self.records)

    def predict(self, factors: dict[str, float] | None = None) -> dict[str, Any]:
        def active(vid: str) -> bool:
            b = self.bound.get(vid)
            return b is not None and b.status in ("active", "idle")

        return ledger.predict(self.records, self.plans, self._t, [v.id for v in self.mission.vehicles], active,
                              timed=self.options.timed, factors=factors)

    # -- restart --------------------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        return {
            "kind": "imc",
            "sim_time_s": round(self._t, 3),
            "vehicles": self.vehicle_views(),
            "records": [r.to_dict() for r in self.records.values()],
            "plans": list(self.plans),
            "imc": {
                "dispatch_wall": self.dispatch_wall,
                "time_scale": self.time_scale,
                "bindings": dict(self.options.bindings),
                "failure": self._failure,
                "delivered_at": dict(self.delivered_at),
                "bound": {vid: {"system": b.system, "imc_id": b.imc_id, "plan_id": b.plan_id, "status": b.status,
                                "current": list(b.current) if b.current is not None else None,
                                "man_id": b.man_id, "seen_executing": b.seen_executing, "held": sorted(b.held),
                                "delivered": sorted(b.delivered), "distance_m": b.distance_m,
                                "last_pos": list(b.last_pos) if b.last_pos else None, "words": b.words,
                                "t0": b.t0}
                          for vid, b in self.bound.items()},
            },
        }

    def fold_in(self, messages: list[dict[str, Any]]) -> bool:
        """What was stored after the snapshot happened on the vehicles: its step events and the
        vehicles' outcomes are folded into the records (the telemetry cannot say them again)."""
        keys = {(r.plan_id, r.step): k for k, r in sorted(self.records.items())}  # the latest plan_no wins
        for m in messages:
            b = self.bound.get(m.get("vehicle") or "")
            if b is None:
                continue
            if m.get("type") == "event" and m.get("kind") in ("start", "end", "abandoned"):
                key = keys.get((m.get("plan_id"), m.get("step")))
                rec = self.records.get(key) if key is not None else None
                if rec is None:
                    continue
                t = float(m["actual_s"])
                self._t = max(self._t, t)
                if m["kind"] == "start":
                    self._start(b, key, t)
                    if key[0] == ledger.part_of(self.plans, b.vehicle):
                        b.current, b.seen_executing = key, True
                elif m["kind"] == "end":
                    if rec.status == "pending":
                        self._start(b, key, float(m.get("actual_start_s", t)))
                    self._finish(b, key, t)
                elif rec.status in ("pending", "running"):
                    rec.status, rec.actual_end_s = "abandoned", t
            elif m.get("type") == "vehicle" and b.status == "active":
                if m.get("kind") == "plan_completed":
                    b.current, b.status = None, "done"
                elif m.get("kind") == "plan_failed":
                    b.current, b.status = None, "failed"
                    self._failure = self._failure or f"{b.vehicle} ({b.system}): {m.get('message', '')}"
        self._events.clear()  # stored already
        return True

    @classmethod
    def restore(cls, snapshot: dict[str, Any], plans: list[tuple[PlanDocument, Mission]], options: FleetOptions,
                link: ImcLink, clock: Callable[[], float] = time.time, **kw: Any) -> ImcFleet:
        """The fleet of an execution that ran when the server stopped: no dispatch again."""
        imc = snapshot.get("imc")
        if not isinstance(imc, dict) or imc.get("dispatch_wall") is None or not plans:
            raise ValueError("not an IMC execution's snapshot (or it was never dispatched)")
        if len(plans) != len(snapshot.get("plans", [])):
            raise ValueError("the snapshot's plans and the plans given differ")
        # the bindings and time multiplier the vehicles were dispatched with are the snapshot's
        options = replace(options, kind="imc", bindings=dict(imc.get("bindings") or options.bindings),
                          time_scale=float(imc.get("time_scale") or options.time_scale))
        fleet = cls(plans[0][0], plans[0][1], options, link, clock, check=False, **kw)
        for i, (plan, mission) in enumerate(plans[1:], start=1):
            entry = snapshot["plans"][i]
            fleet._t = float(entry["offset_s"])
            given = entry.get("vehicles")
            fleet._load(plan, mission, set(given) if given is not None else None, bool(entry.get("home")))
        fleet.plans = [dict(p) for p in snapshot["plans"]]
        fleet.records = {(r["plan_no"], r["step"]): StepRecord.from_dict(r) for r in snapshot["records"]}
        fleet.dispatch_wall = float(imc["dispatch_wall"])
        fleet._t = float(snapshot.get("sim_time_s", 0.0))
        fleet._failure = imc.get("failure")
        fleet.delivered_at = dict(imc.get("delivered_at") or {})
        for vid, d in (imc.get("bound") or {}).items():
            b = fleet.bound.get(vid)
            if b is None:
                continue
            b.imc_id, b.plan_id, b.status = d.get("imc_id"), d.get("plan_id", b.plan_id), d.get("status", "active")
            b.current = tuple(d["current"]) if d.get("current") else None  # type: ignore[assignment]
            b.man_id, b.seen_executing = d.get("man_id", ""), bool(d.get("seen_executing"))
            b.held, b.delivered = set(d.get("held", [])), set(d.get("delivered", []))
            b.distance_m, b.words = float(d.get("distance_m", 0.0)), d.get("words", "")
            b.t0 = float(d["t0"]) if d.get("t0") is not None else None
            b.last_pos = tuple(d["last_pos"]) if d.get("last_pos") else None  # type: ignore[assignment]
            b.restored = True
        fleet._seq = 0  # everything the (new) link heard since it started is news to this fleet
        return fleet
