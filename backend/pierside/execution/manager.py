"""The executive: a fleet running a stored plan in (scaled) real time, replanning, robustness.

The executive drives a `fleet.Fleet` and asks nothing of what it is: the simulated fleet
(`simulator.FleetSimulator`) or real vehicles (`imc_fleet.ImcFleet`). Its parts are handed in
when the app is built: the `Planner`, the store, the `Publisher` (the bus), the clock and the
`fleet.FleetProvider`.

One asyncio task per running execution moves the fleet's clock on so that `time_scale` fleet
seconds pass per real second (`Fleet.advance`, at most ~25 ms of work per 50 ms tick, so a busy
simulation slips rather than starving the server; the slip is reported as `lag_s`). Real vehicles
(fleet imc) are timed by their own clocks instead: `time_scale` is not used for them (the view
says null) and `lag_s` is 0. Everything it says is a `models.execution` message on the bus topic
`execution:<id>`:

- `state`: the vehicles and the fleet's time, every 2 s of fleet time but at most 5 times per
  real second (a modem's rate, and what a console can draw);
- `event`: a step started, ended (with planned and actual times and the difference), was
  abandoned (abort, replan, empty battery); also `replanned`, `replan_failed`, `battery_empty`;
- `alert`: a vehicle's predicted delay (its remaining steps at the durations seen so far in this
  execution, the robustness priors until there are 3 of a kind) passed the operator's threshold
  `alert_delay_s` (again at 2x, 3x, ...); on real vehicles also at once when a vehicle's part failed
  (which vehicle, in its words) and when a contact is lost past its threshold (its last position, how
  long ago); `proposal`: a replan ready to look at;
- `event` `preflight` (the checklist it was dispatched on, who confirmed its warnings), `stopped`
  (the operator stopped a vehicle's plan), `emergency_abort` (the operator aborted it: IMC Abort);
- `vehicle`: what a real vehicle's link said (dispatched, failed, contact lost, ...);
- `done`: the execution ended (done, aborted, failed), with the discrepancy table and the tasks
  never delivered. It ends when every vehicle's part ended (completed, failed, stopped), whatever
  the others did: a failed part does not stop the following of the others, and the execution is
  `failed` once they all ended; `done` needs every task delivered (`_end_status`).

A stop (`abort`) sends every STOP at once and answers within STOP_ANSWER_S; what is not
acknowledged by then goes on in the background (the view's `stopping` names it) and a stop of
every vehicle ends the execution once the STOPs are answered or their deadline passed.

Persistence (`writer.ExecutionWriter`, off the event loop, in order): every message but `state`
is stored with its `seq` about twice a second; a snapshot (the view, every step's record, the
fleet's whole state, the last `seq`) every 2 real seconds and at every change of status, in one
transaction with the messages up to it.

Restart (`startup`): an execution the store says is `running` goes on from its last snapshot:
the provider rebuilds its fleet (the simulator from its saved state, random streams included;
real vehicles are followed again from their telemetry), the messages stored after the snapshot's
`seq` go to `Fleet.fold_in`: dropped for the simulator (the resumed run says them again, the
same), kept and folded into the records for real vehicles (they happened); its loop starts again. Only what cannot go on (a plan gone from the store, a snapshot that does not
fit) becomes `interrupted`. `shutdown` leaves a snapshot of every running execution for that.

Replanning (`replan`): the fleet's clock is paused while the planner runs (a simulated fleet
waits where it is), the new mission is built from the fleet's state at that instant, and when a
plan is found the vehicles that take work switch to it (`takers`: by default not those the
operator stopped, aborted or sent home, nor those whose part failed or whose battery is empty;
the request's `vehicles` names them otherwise); the others keep what they do. If none is found
the old plan continues. `replan_preview` plans the same without switching: the plan is the
execution's proposal, naming what each vehicle gets, switched to by `adopt` once confirmed and
only while the fleet is as it was planned from (`_basis`); the simulated fleet waits for it
(PREVIEW_HOLD_S at most). `bring_home` gives a stopped or failed vehicle its own plan to its
depot (`core.home`), the others untouched. An execution is `done` only when all its tasks (those
of every plan it ran, `_Run.tasks`) were delivered (`_end_status`). Choices:

- an action in progress is abandoned (a survey is redone whole, a sample again, a communicate
  again): the contract's plans start every vehicle at t = 0 and data counts only for a finished
  action, so finishing it first would need per-vehicle start times the plan format lacks;
- positions and batteries are the fleet's now (batteries rounded down to the mWh); a vehicle with
  an empty battery is marked unavailable;
- tasks whose data was delivered are removed; tasks `tasks` replaces are the remaining ones;
- data held but not delivered by a vehicle that takes work stays a task of the new mission, said
  in the contract's own terms: a sample task pinned to its holder (`held_by`) at the holder's
  position, lasting a millisecond, so the plan only carries the data home and communicates it;
  this holds even when `tasks` replaces the remaining ones (a task there whose data is held is its
  hand-over, not a task to do again). Any checker of the contract's rules accepts such a plan.
  Data held by a vehicle that takes no work is left out (not collected again) and said so in the
  proposal's `left`: bring that vehicle home to deliver it.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any, Protocol

from pydantic import BaseModel

from ..core.checker import chart_problems
from ..core.home import NoWayHome, home_plan
from ..core.planner import PlanOutcome, new_plan_id
from ..models.execution import (
    AlertMessage,
    DoneMessage,
    EventKind,
    EventMessage,
    ExecutionStatus,
    ExecutionSummary,
    ExecutionView,
    ProposalMessage,
    StateMessage,
    VehicleMessage,
    parse_message,
    wire,
)
from ..models.mission import Mission, SampleTask, Task
from ..models.plan import PlanDocument
from ..store.base import ExecutionRecord, Store
from . import preflight, replanning, robustness
from .fleet import Fleet, FleetOptions, FleetProvider
from .simulator import DEFAULT_DT_S, discrepancy_table
from .writer import ExecutionWriter

log = logging.getLogger("pierside.execution")

TICK_S = 0.05
STEP_BUDGET_S = 0.025
SLIP_S = 50 * DEFAULT_DT_S  # fleet seconds behind before the clock slips instead of bursting later
STATE_SIM_S = 2.0
STATE_REAL_S = 0.2
PERSIST_EVENTS_S = 0.5
PERSIST_STATE_S = 2.0
MAX_EVENTS_FOLDED = 100_000  # far more than 2 s of messages (a snapshot every PERSIST_STATE_S)
PREDICT_REAL_S = 0.5
FLUSH_WAIT_S = 5.0
MAX_RUNNING = 32
DEFAULT_ALERT_DELAY_S = 600.0
MIN_ALERT_DELAY_S = 1.0  # a vanishing threshold would make a delay an alert level past any integer
# a replan proposal per alert, at most this often in fleet time, planned this quickly
PROPOSAL_EVERY_SIM_S = 600.0
PROPOSAL_TIME_LIMIT_S = 3.0
# a stop answers within this (real s); STOPs not acknowledged by then go on in the background,
# the view's `stopping` names them
STOP_ANSWER_S = 2.0
# the simulated fleet waits this long (real s) at most for the operator to confirm a preview
PREVIEW_HOLD_S = 120.0


class ConflictError(ValueError):
    """The request does not fit the execution's or the plan's state (HTTP 409)."""


class UnknownVehicle(ValueError):
    """A request names a vehicle the execution does not have (HTTP 422 naming it)."""

    def __init__(self, index: int, vehicle: str) -> None:
        super().__init__(f"no vehicle {vehicle!r} in this execution")
        self.index = index


class Planner(Protocol):
    """Plans a mission and stores the plan (the api builds it around its solver pool)."""

    async def plan(self, mission: Mission, mission_id: str, engine: str, time_limit_s: float) -> PlanOutcome: ...

    def ensure_capacity(self, time_limit_s: float) -> None:
        """Raise (the pool's Busy) when a solve of this length cannot be taken now."""
        ...


class Publisher(Protocol):
    def publish(self, topic: str, message: dict[str, Any]) -> None: ...


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def topic(execution_id: str) -> str:
    return f"execution:{execution_id}"


def _keep_task_docs(run: _Run, mission: Mission) -> None:
    """Remember each task as first given (a held task's hand-over is not its document): a later
    replan or a way home still knows the payload of data held since."""
    for t in mission.tasks:
        if t.id not in run.task_docs and not (isinstance(t, SampleTask) and t.held_by):
            run.task_docs[t.id] = t.model_dump(mode="json", exclude_none=True)


@dataclass
class _Run:
    id: str
    plan_id: str
    original_plan_id: str
    mission_id: str
    fleet: Fleet
    options: FleetOptions
    alert_delay_s: float
    created_at: str
    writer: ExecutionWriter
    status: ExecutionStatus = "running"
    message: str | None = None
    task: asyncio.Task[None] | None = None
    paused: bool = False
    replanning: bool = False
    pending: list[dict[str, Any]] = field(default_factory=list)  # stored messages not yet handed to the writer
    seq: int = 0
    alert_level: dict[str, int] = field(default_factory=dict)
    alerts: list[dict[str, Any]] = field(default_factory=list)
    replans: list[dict[str, Any]] = field(default_factory=list)
    prediction: dict[str, Any] = field(default_factory=dict)
    lag_s: float = 0.0
    updated_at: str = ""
    proposal: dict[str, Any] | None = None
    proposing: bool = False
    done_message: dict[str, Any] | None = None
    learnt: set[tuple[int, int]] = field(default_factory=set)  # records the learner has counted
    preflight: dict[str, Any] | None = None  # imc: the checklist it was dispatched on
    failure_said: bool = False
    commanding: int = 0  # a stop or an abort under way: the loop does not end the execution meanwhile
    tasks: set[str] = field(default_factory=set)  # the execution's tasks: what must be delivered for `done`
    task_docs: dict[str, dict[str, Any]] = field(default_factory=dict)  # every task it had, as first given
    stopped: set[str] = field(default_factory=set)  # stopped, aborted, failed or sent home: no work by default
    operator_stopped: bool = False  # the operator stopped or aborted some vehicle's part
    proposal_basis: dict[str, Any] | None = None  # what the proposal was planned from (see _basis)
    preview_until: float | None = None  # sim: the clock waits for the operator's confirmation until then


class ExecutionManager:
    def __init__(self, *, store: Store, publisher: Publisher, planner: Planner, fleets: FleetProvider,
                 clock: Callable[[], float] = time.monotonic, max_time_limit_s: float = 300.0,
                 propose_on_alert: bool = True) -> None:
        self.store = store
        self.publisher = publisher
        self.planner = planner
        self.fleets = fleets
        self.clock = clock
        self.max_time_limit_s = max_time_limit_s
        self.propose_on_alert = propose_on_alert
        self.runs: dict[str, _Run] = {}
        self.learner = robustness.DurationLearner()
        self._background: set[asyncio.Task[None]] = set()

    # -- lifecycle ------------------------------------------------------------------------------
    async def startup(self) -> int:
        """Read the learnt factors once; go on with the executions a previous process left running.
        Returns how many were resumed."""
        await asyncio.to_thread(self.learner.load, self.store)
        resumed = 0
        for rec in await asyncio.to_thread(self.store.list_executions, "running"):
            try:
                await self._resume(rec)
                resumed += 1
            except (KeyError, ValueError) as e:
                await self._interrupt(rec, f"interrupted: the execution could not go on after a restart ({e})")
        if resumed:
            log.info("resumed %d execution(s)", resumed)
        return resumed

    async def shutdown(self) -> None:
        """Stop every loop and leave a snapshot of each running execution (the next start resumes it)."""
        tasks = list(self._background)
        for t in tasks:
            t.cancel()
        for run in self.runs.values():
            if run.task is not None and not run.task.done():
                run.task.cancel()
                tasks.append(run.task)
        for t in tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        for run in self.runs.values():
            if run.status == "running":
                self._emit_fleet(run)
                self._snapshot(run)
            await run.writer.close()
        self.runs.clear()

    async def _interrupt(self, rec: ExecutionRecord, message: str) -> None:
        st = dict(rec.state)
        seq = int(st.get("seq") or 0) + 1
        done = DoneMessage(execution_id=rec.id, seq=seq, status="interrupted", sim_time_s=st.get("sim_time_s") or 0.0,
                           planned_makespan_s=st.get("planned_makespan_s"),
                           discrepancy=discrepancy_table(st.get("records") or []),
                           delivered_tasks=st.get("delivered_tasks") or [],
                           tasks_left=(st.get("progress") or {}).get("tasks_left") or [], message=message)
        st.update(message=message, interrupted_at=_now(), seq=seq)
        st.pop("fleet_state", None)
        summary = dict(rec.summary or {})
        await asyncio.to_thread(self.store.save_execution,
                                ExecutionRecord(rec.id, rec.plan_id, "interrupted", st, rec.created_at, _now(),
                                                summary, robustness.ratios_from_records(st.get("records") or [])),
                                [wire(done)])
        log.warning("execution %s: %s", rec.id, message)

    async def _resume(self, rec: ExecutionRecord) -> None:
        st = rec.state
        if "fleet_state" not in st:
            raise ValueError("it was stored without its fleet's state")
        plans = [await asyncio.to_thread(self.load_plan, p["plan_id"], solved_only=False) for p in st["plans"]]
        options = self._options_of(st)
        fleet = self.fleets.restore(st["fleet_state"], plans, options)
        seq = int(st["seq"])
        later = await asyncio.to_thread(self.store.list_events, rec.id, seq, MAX_EVENTS_FOLDED)
        if fleet.fold_in(later):  # real vehicles: what was stored after the snapshot happened
            seq = max([seq, *(int(m["seq"]) for m in later)])
            dropped = 0
        else:
            dropped = await asyncio.to_thread(self.store.truncate_events, rec.id, seq)
        run = _Run(id=rec.id, plan_id=rec.plan_id, original_plan_id=st["original_plan_id"],
                   mission_id=st["mission_id"], fleet=fleet, options=options, alert_delay_s=st["alert_delay_s"],
                   created_at=rec.created_at, writer=ExecutionWriter(self.store, rec.id), seq=seq,
                   alert_level=dict(st.get("alert_level") or {}), alerts=list(st.get("alerts") or []),
                   replans=list(st.get("replans") or []), proposal=st.get("proposal"), message=st.get("message"),
                   updated_at=rec.updated_at, preflight=st.get("preflight"),
                   stopped=set(st.get("stopped") or []), operator_stopped=bool(st.get("operator_stopped")),
                   proposal_basis=st.get("proposal_basis"))
        for _plan, m in plans:
            _keep_task_docs(run, m)
        run.tasks = set(st["execution_tasks"]) if "execution_tasks" in st else (
            {t.id for t in fleet.mission.tasks} | fleet.delivered())
        self.runs[run.id] = run
        run.task = asyncio.create_task(self._loop(run), name=f"execution-{run.id}")
        log.info("execution %s resumed at %.1f s (seq %d, %d later message(s) dropped)", run.id, fleet.t, seq,
                 dropped)

    @staticmethod
    def _options_of(st: dict[str, Any]) -> FleetOptions:
        # an execution on real vehicles has no time scale (null): its vehicles' clocks time it
        return FleetOptions(kind=st.get("fleet", "sim"), time_scale=float(st.get("time_scale") or 60.0),
                            seed=int(st["seed"]),
                            sea=st["sea"], timed=bool(st.get("timed")), padding_s=float(st.get("padding_s") or 0.0),
                            bindings=dict(st.get("bindings") or {}))

    # -- loading ------------------------------------------------------------------------------
    def load_plan(self, plan_id: str, *, solved_only: bool = True) -> tuple[PlanDocument, Mission]:
        """The stored plan and its mission (blocking: call it in a thread). KeyError: unknown plan
        (or mission gone); ConflictError: not solved."""
        doc = self.store.get_plan(plan_id)
        if doc is None:
            raise KeyError(f"no plan {plan_id!r}")
        if solved_only and doc.get("status") != "solved":
            raise ConflictError(f"plan {plan_id} is {doc.get('status')}: only a solved plan can be executed, "
                                "evaluated or exported")
        plan = PlanDocument.model_validate(doc)
        mrec = self.store.get_mission(plan.mission_id)
        if mrec is None:
            raise KeyError(f"the mission {plan.mission_id!r} of plan {plan_id!r} is gone")
        return plan, Mission.model_validate(mrec.doc)

    # -- start ----------------------------------------------------------------------------------
    async def start(self, plan_id: str, options: FleetOptions, *,
                    alert_delay_s: float = DEFAULT_ALERT_DELAY_S) -> ExecutionView:
        """A new execution of the plan. KeyError, ConflictError, ValueError (options), and from the
        provider BindingError (bindings that do not fit) and DispatchError (a vehicle refused);
        preflight.PreflightError when real vehicles fail their pre-flight check or its warnings were
        not confirmed (`options.confirm_warnings` and `confirmed_by`)."""
        if not alert_delay_s >= MIN_ALERT_DELAY_S:
            raise ValueError(f"alert_delay_s must be >= {MIN_ALERT_DELAY_S:g}")
        plan, mission = await asyncio.to_thread(self.load_plan, plan_id)
        # the mission's chart may have changed since planning (a keep-out area drawn, new soundings):
        # a plan that now crosses it is refused, on both fleets, with the reason
        problems = await asyncio.to_thread(chart_problems, mission, plan)
        if problems:
            raise ConflictError(f"plan {plan_id} breaks its mission's chart as it is now; plan again: "
                                + "; ".join(problems[:5]))
        if sum(1 for r in self.runs.values() if r.status == "running") >= MAX_RUNNING:
            raise ConflictError(f"{MAX_RUNNING} executions are running already; abort one first")
        fleet = self.fleets.create(plan, mission, options)
        report = await fleet.preflight()
        if report is not None:  # real vehicles: a fail or unconfirmed warnings refuse it, nothing sent
            report = preflight.gate(report, options.confirm_warnings, options.confirmed_by)
        try:
            await fleet.dispatch()
        except BaseException:
            with contextlib.suppress(Exception):  # stop what was sent before the refusal
                await fleet.hold(None)
            raise
        eid = "x-" + uuid.uuid4().hex[:12]
        t = _now()
        run = _Run(id=eid, plan_id=plan.id, original_plan_id=plan.id, mission_id=plan.mission_id, fleet=fleet,
                   options=options, alert_delay_s=float(alert_delay_s), created_at=t, updated_at=t,
                   writer=ExecutionWriter(self.store, eid),
                   preflight=report.model_dump(mode="json") if report is not None else None,
                   tasks={t.id for t in mission.tasks})
        _keep_task_docs(run, mission)
        self.runs[eid] = run
        if report is not None:
            self._say(run, EventMessage(**self._next(run), kind="preflight", plan_id=plan.id, status=report.status,
                                        actual_s=0.0, sim_time_s=0.0, message=preflight.summary(report)))
        self._emit_fleet(run)
        self._snapshot(run)
        run.task = asyncio.create_task(self._loop(run), name=f"execution-{eid}")
        return self.view(run)

    # -- the loop -------------------------------------------------------------------------------
    async def _loop(self, run: _Run) -> None:
        fleet = run.fleet
        clock = self.clock
        base_real, base_t = clock(), fleet.t
        last_events = last_persist = last_predict = clock()
        try:
            self._publish_state(run)
            last_state_real, last_state_t = clock(), fleet.t
            while run.status == "running":
                await asyncio.sleep(TICK_S)
                if run.status != "running":
                    break
                now = clock()
                if run.preview_until is not None and now >= run.preview_until:
                    run.preview_until = None  # not confirmed in time: the simulated fleet goes on
                if run.paused or run.preview_until is not None:
                    base_real, base_t = now, fleet.t
                target = base_t + (now - base_real) * run.options.time_scale
                fleet.advance(target, time.perf_counter() + STEP_BUDGET_S)
                behind = target - fleet.t
                # real vehicles run on their own clocks: there is nothing for them to lag behind
                run.lag_s = round(max(0.0, behind) / run.options.time_scale, 3) if fleet.kind == "sim" else 0.0
                if behind > SLIP_S:  # cannot keep up: slip instead of bursting later
                    base_real, base_t = now, fleet.t
                ended = self._emit_fleet(run)
                if ended or now - last_predict >= PREDICT_REAL_S or fleet.done:
                    self._check_alerts(run)
                    last_predict = now
                if fleet.failure is not None and not run.failure_said and not fleet.done:
                    # one part failed: said at once (its alert), the others are followed to their ends
                    run.failure_said = True
                    run.message = f"{fleet.failure}; the other vehicles are followed to the end of their parts"
                if fleet.done and not run.commanding:
                    self._finish(run, self._end_status(run))
                    break
                if fleet.t - last_state_t >= STATE_SIM_S and now - last_state_real >= STATE_REAL_S:
                    self._publish_state(run)
                    last_state_real, last_state_t = now, fleet.t
                if now - last_persist >= PERSIST_STATE_S:
                    self._snapshot(run)
                    last_persist = last_events = now
                elif now - last_events >= PERSIST_EVENTS_S:
                    self._hand_over(run)
                    last_events = now
        except asyncio.CancelledError:
            raise
        except Exception as e:  # a fleet bug must not kill the server; say so in the execution
            log.exception("execution %s failed", run.id)
            run.message = f"the executive failed: {type(e).__name__}: {e}"
            with contextlib.suppress(Exception):
                await fleet.hold(None)
            with contextlib.suppress(Exception):
                self._finish(run, "failed")

    # -- messages -------------------------------------------------------------------------------
    def _say(self, run: _Run, msg: BaseModel) -> dict[str, Any]:
        """A stored message: numbered, kept for the writer, published."""
        doc = wire(msg)
        run.pending.append(doc)
        self.publisher.publish(topic(run.id), doc)
        return doc

    def _next(self, run: _Run) -> dict[str, Any]:
        run.seq += 1
        return {"execution_id": run.id, "seq": run.seq}

    def _emit_fleet(self, run: _Run) -> bool:
        """The fleet's step events and the link's notices since last time; True if a step ended."""
        ended = False
        for e in run.fleet.drain_events():
            ended |= e["kind"] in ("end", "abandoned")
            self._say(run, EventMessage(**self._next(run), **e))
        for n in run.fleet.drain_notices():
            self._say(run, VehicleMessage(**self._next(run), **n))
        for a in run.fleet.drain_alerts():
            self._vehicle_alert(run, a)
        return ended

    def _vehicle_alert(self, run: _Run, a: dict[str, Any]) -> None:
        """A real vehicle's alert (a failed part, a lost contact), with its prediction now."""
        fleet = run.fleet
        pred = run.prediction if run.prediction.get("vehicles") else fleet.predict(
            robustness.live_factors(fleet.records.values()))
        p = pred["vehicles"].get(a["vehicle"]) or {"predicted_delay_s": 0.0, "predicted_end_s": round(fleet.t, 3),
                                                   "planned_end_s": round(fleet.t, 3)}
        msg = AlertMessage(**self._next(run), vehicle=a["vehicle"], predicted_delay_s=p["predicted_delay_s"],
                           threshold_s=float(a.get("threshold_s") or 0.0), predicted_end_s=p["predicted_end_s"],
                           planned_end_s=p["planned_end_s"], predicted_makespan_s=pred["predicted_makespan_s"],
                           planned_makespan_s=pred["planned_makespan_s"], sim_time_s=round(fleet.t, 3),
                           plan_id=run.plan_id, message=a["message"])
        self._say(run, msg)
        run.alerts = [*run.alerts, msg.model_dump(exclude={"type", "execution_id", "seq"})][-50:]

    def _state_message(self, run: _Run) -> StateMessage:
        fleet = run.fleet
        return StateMessage(execution_id=run.id, status=run.status, sim_time_s=round(fleet.t, 3),
                            vehicles=fleet.vehicle_views(), progress=self._progress(run), plan_id=run.plan_id,
                            predicted_delay_s=run.prediction.get("predicted_delay_s"), replanning=run.replanning)

    def _publish_state(self, run: _Run) -> None:
        self.publisher.publish(topic(run.id), wire(self._state_message(run)))

    def _tasks_left(self, run: _Run) -> list[str]:
        return sorted(run.tasks - run.fleet.delivered())

    def _progress(self, run: _Run) -> dict[str, Any]:
        """The fleet's step counts, with the execution's tasks: those of every plan it ran, not only
        the latest's (a replan's mission holds only what was left)."""
        p = run.fleet.progress()
        delivered = run.fleet.delivered()
        p["tasks_total"] = len(run.tasks | delivered)
        p["tasks_left"] = sorted(run.tasks - delivered)
        return p

    def _end_status(self, run: _Run) -> ExecutionStatus:
        """How an execution whose parts all ended ends: `failed` when a part failed; `done` only with
        every task's data delivered; with tasks left, `aborted` when the operator stopped a part,
        else `failed` (a battery ran out). The message says which tasks are left, and why."""
        fleet = run.fleet
        left = self._tasks_left(run)
        tail = f"; tasks not delivered: {', '.join(left)}" if left else ""
        if fleet.failure is not None:
            run.message = fleet.failure.rstrip("; ") + tail  # DUNE's words may end with their own ';'
            return "failed"
        if not left:
            return "done"
        views = fleet.vehicle_views()
        stopped = sorted(v for v in run.stopped if v in views and views[v]["status"] != "done")
        empty = sorted(v for v, x in views.items() if x["status"] == "battery_empty")
        if run.operator_stopped:
            run.message = (f"ended with {', '.join(stopped)} stopped by the operator" if stopped
                           else "ended after the operator stopped a part") + tail
            return "aborted"
        run.message = (f"{', '.join(empty)}: battery empty" if empty else "the parts ended") + tail
        return "failed"

    def _finish(self, run: _Run, status: ExecutionStatus) -> None:
        fleet = run.fleet
        self._emit_fleet(run)
        run.status = status
        self._check_alerts(run)
        done = DoneMessage(**self._next(run), status=status, sim_time_s=round(fleet.t, 3),
                           makespan_s=round(fleet.actual_makespan(), 3),
                           planned_makespan_s=round(fleet.planned_makespan(), 3), discrepancy=fleet.discrepancy(),
                           delivered_tasks=sorted(fleet.delivered()), tasks_left=self._tasks_left(run),
                           message=run.message)
        self._publish_state(run)
        run.done_message = self._say(run, done)
        fresh = [r for k, r in fleet.records.items() if k not in run.learnt]
        run.learnt.update(fleet.records)
        self.learner.add(robustness.ratios_from_records(fresh))
        self._snapshot(run)

    def _check_alerts(self, run: _Run) -> None:
        fleet = run.fleet
        factors = robustness.live_factors(fleet.records.values())
        pred = fleet.predict(factors)
        pred["factors"] = {k: round(v, 4) for k, v in factors.items()}
        run.prediction = pred
        thr = run.alert_delay_s
        for vid, p in pred["vehicles"].items():
            delay = p["predicted_delay_s"]
            level = int(delay // thr) if delay >= thr else 0
            prev = run.alert_level.get(vid, 0)
            if level > prev:
                msg = AlertMessage(**self._next(run), vehicle=vid, predicted_delay_s=delay, threshold_s=thr,
                                   predicted_end_s=p["predicted_end_s"], planned_end_s=p["planned_end_s"],
                                   predicted_makespan_s=pred["predicted_makespan_s"],
                                   planned_makespan_s=pred["planned_makespan_s"], sim_time_s=round(fleet.t, 3),
                                   plan_id=run.plan_id,
                                   message=f"{vid} is predicted {delay:.0f} s late (threshold {thr:.0f} s)")
                self._say(run, msg)
                run.alerts = [*run.alerts, msg.model_dump(exclude={"type", "execution_id", "seq"})][-50:]
                self._maybe_propose(run)
            if level != prev and (level > prev or delay < 0.8 * thr * max(prev, 1)):
                run.alert_level[vid] = level

    def _maybe_propose(self, run: _Run) -> None:
        """An alert comes with a replan ready to look at: planned from the fleet's state at the
        alert, stored, but not switched to (the operator decides; `replan` plans afresh then)."""
        if run.proposing or run.replanning or run.status != "running" or not self.propose_on_alert:
            return
        if run.proposal is not None and run.proposal.get("preview"):
            return  # the operator's preview waits for a confirmation: it is not replaced under them
        last = run.proposal["at_s"] if run.proposal else None
        if last is not None and run.fleet.t - last < PROPOSAL_EVERY_SIM_S:
            return
        run.proposing = True
        task = asyncio.get_running_loop().create_task(self._propose(run))
        self._background.add(task)
        task.add_done_callback(self._background.discard)

    async def _propose(self, run: _Run) -> None:
        try:
            at = run.fleet.t
            takers = self.takers(run)
            doc, left = replanning.replan_doc(run.fleet, takers, run.stopped, run.task_docs)
            mission = Mission.model_validate(doc)
            basis = replanning.basis(run.fleet, run.stopped)
            self.planner.ensure_capacity(PROPOSAL_TIME_LIMIT_S)
            mission_id = await self._store_mission(mission)
            plan = (await self.planner.plan(mission, mission_id, "auto", PROPOSAL_TIME_LIMIT_S)).plan
            if plan.status != "solved" or plan.makespan_s is None:
                return
            if run.proposal is not None and run.proposal.get("preview"):
                return  # the operator asked for a preview meanwhile: theirs stays
            self._propose_plan(run, plan, mission, mission_id, at, takers, left, preview=False)
            run.proposal_basis = basis
        except Exception as e:  # busy planner, a mission that cannot be built: no proposal, no harm
            log.info("no replan proposal for %s: %s", run.id, e)
        finally:
            run.proposing = False

    # -- persistence ----------------------------------------------------------------------------
    def _hand_over(self, run: _Run) -> None:
        if run.pending:
            evs, run.pending = run.pending, []
            run.writer.put(evs)

    def _snapshot(self, run: _Run) -> None:
        """The snapshot and every message up to it, to the writer (one transaction)."""
        run.updated_at = _now()
        view = self.view(run)
        fleet = run.fleet
        state = {
            **view.model_dump(mode="json", exclude={"id", "plan_id", "status", "created_at", "updated_at",
                                                    "steps", "lag_s", "replanning"}),
            "records": [r.to_dict() for r in fleet.records.values()],
            "seq": run.seq,
            "execution_tasks": sorted(run.tasks),
            "operator_stopped": run.operator_stopped,
            "proposal_basis": run.proposal_basis,
            "alert_level": dict(run.alert_level),
            "prediction": {k: v for k, v in run.prediction.items() if k != "vehicles"},
        }
        if run.status == "running":
            state["fleet_state"] = fleet.snapshot()
        summary = view.model_dump(mode="json", include=set(ExecutionSummary.model_fields)
                                  - {"id", "plan_id", "status", "created_at", "updated_at"})
        ratios = robustness.ratios_from_records(fleet.records.values()) if run.status != "running" else None
        evs, run.pending = run.pending, []
        run.writer.put(evs, ExecutionRecord(run.id, run.plan_id, run.status, state, run.created_at, run.updated_at,
                                            summary, ratios))

    # -- reading --------------------------------------------------------------------------------
    def view(self, run: _Run, *, steps: bool = False) -> ExecutionView:
        fleet = run.fleet
        pred = run.prediction or fleet.predict(robustness.live_factors(fleet.records.values()))
        o = run.options
        return ExecutionView(
            id=run.id, plan_id=run.plan_id, original_plan_id=run.original_plan_id, mission_id=run.mission_id,
            status=run.status, fleet=fleet.kind, bindings=dict(o.bindings), sim_time_s=round(fleet.t, 3),
            vehicles=fleet.vehicle_views(), discrepancy=fleet.discrepancy(),
            time_scale=o.time_scale if fleet.kind == "sim" else None, seed=o.seed,
            sea=o.sea, timed=o.timed, padding_s=o.padding_s, alert_delay_s=run.alert_delay_s,
            progress=self._progress(run), delivered_tasks=sorted(fleet.delivered()),
            held_tasks={k: sorted(v) for k, v in fleet.held().items() if v},
            planned_makespan_s=round(fleet.planned_makespan(), 3),
            predicted_makespan_s=pred.get("predicted_makespan_s"), predicted_delay_s=pred.get("predicted_delay_s"),
            actual_makespan_s=round(fleet.actual_makespan(), 3) if run.status != "running" else None,
            plans=list(fleet.plans), replans=run.replans, replanning=run.replanning, alerts=run.alerts[-20:],
            lag_s=run.lag_s, message=run.message, proposal=run.proposal, preflight=run.preflight,
            stopped=sorted(run.stopped), stopping=fleet.stopping(),
            clocks=fleet.clocks(), created_at=run.created_at,
            updated_at=run.updated_at, steps=[r.to_dict() for r in fleet.records.values()] if steps else None)

    @staticmethod
    def _view_from_record(rec: ExecutionRecord, *, steps: bool = False) -> ExecutionView:
        st = rec.state
        records = st.get("records") or []
        keep = set(ExecutionView.model_fields) - {"steps", "discrepancy"}
        return ExecutionView.model_validate({
            "original_plan_id": rec.plan_id, "sim_time_s": 0.0,
            **{k: v for k, v in st.items() if k in keep},
            "id": rec.id, "plan_id": rec.plan_id, "status": rec.status, "created_at": rec.created_at,
            "updated_at": rec.updated_at, "discrepancy": discrepancy_table(records), "replanning": False,
            "lag_s": 0.0, "steps": records if steps else None})

    async def get(self, execution_id: str, *, steps: bool = False) -> ExecutionView:
        run = self.runs.get(execution_id)
        if run is not None:
            return self.view(run, steps=steps)
        rec = await asyncio.to_thread(self.store.get_execution, execution_id)
        if rec is None:
            raise KeyError(f"no execution {execution_id!r}")
        return self._view_from_record(rec, steps=steps)

    async def list(self, status: ExecutionStatus | None = None, limit: int = 1000,
                   offset: int = 0) -> list[ExecutionSummary]:
        """Newest first, from the store's summaries (the live executions' own figures are fresher)."""
        live = {run.id: ExecutionSummary(id=run.id, plan_id=run.plan_id, status=run.status, fleet=run.fleet.kind,
                                         sim_time_s=round(run.fleet.t, 3), sea=run.options.sea,
                                         time_scale=run.options.time_scale if run.fleet.kind == "sim" else None,
                                         seed=run.options.seed,
                                         progress=self._progress(run), created_at=run.created_at,
                                         updated_at=run.updated_at)
                for run in self.runs.values()}

        def build() -> list[ExecutionSummary]:  # in a thread: a long history is many models
            out = []
            for row in self.store.list_execution_summaries(status, limit, offset):
                item = live.get(row.id)
                if item is None:
                    known = {k: v for k, v in row.summary.items() if k in ExecutionSummary.model_fields}
                    item = ExecutionSummary.model_validate({**known, "id": row.id, "plan_id": row.plan_id,
                                                            "status": row.status, "created_at": row.created_at,
                                                            "updated_at": row.updated_at})
                out.append(item)
            if offset == 0:  # started a moment ago, its first snapshot not written yet
                seen = {i.id for i in out}
                out[:0] = sorted((i for i in live.values() if i.id not in seen and status in (None, i.status)),
                                 key=lambda i: i.created_at, reverse=True)
            return out[:limit]

        return await asyncio.to_thread(build)

    async def events(self, execution_id: str, after: int = 0, limit: int = 10000) -> list[dict[str, Any]]:
        """The stored messages after `after`, in order (a live execution's are written first)."""
        run = self.runs.get(execution_id)
        if run is not None:
            self._hand_over(run)
            await run.writer.flush(FLUSH_WAIT_S)
        elif await asyncio.to_thread(self.store.get_execution, execution_id) is None:
            raise KeyError(f"no execution {execution_id!r}")
        def read() -> list[dict[str, Any]]:  # in a thread: up to `limit` messages parsed and checked
            return [parse_message({"execution_id": execution_id, **r})
                    for r in self.store.list_events(execution_id, after, limit)]

        return await asyncio.to_thread(read)

    async def opening(self, execution_id: str) -> list[dict[str, Any]]:
        """What a WebSocket is sent first: the state, and for an execution that is over, the same
        `done` the live stream ended with."""
        view = await self.get(execution_id)
        state = wire(StateMessage(execution_id=execution_id, status=view.status, sim_time_s=view.sim_time_s,
                                  vehicles=view.vehicles, progress=view.progress, plan_id=view.plan_id,
                                  predicted_delay_s=view.predicted_delay_s, replanning=view.replanning))
        if view.status == "running":
            return [state]
        run = self.runs.get(execution_id)
        if run is not None and run.done_message is not None:
            return [state, run.done_message]
        rows = await asyncio.to_thread(self._last_done, execution_id)
        if rows:
            return [state, rows]
        return [state, wire(DoneMessage(execution_id=execution_id, status=view.status, sim_time_s=view.sim_time_s,
                                        makespan_s=view.actual_makespan_s, planned_makespan_s=view.planned_makespan_s,
                                        discrepancy=view.discrepancy, delivered_tasks=view.delivered_tasks,
                                        message=view.message))]

    def _last_done(self, execution_id: str) -> dict[str, Any] | None:
        rec = self.store.get_execution(execution_id)
        seq = int((rec.state if rec else {}).get("seq") or 0)
        rows = self.store.list_events(execution_id, after=max(0, seq - 1), limit=1) if seq else []
        if rows and rows[0].get("type") == "done":
            return parse_message({"execution_id": execution_id, **rows[0]})
        return None

    async def exists(self, execution_id: str) -> bool:
        return execution_id in self.runs or await asyncio.to_thread(self.store.get_execution,
                                                                    execution_id) is not None

    # -- abort ----------------------------------------------------------------------------------
    async def abort(self, execution_id: str, vehicles: list[str] | None = None) -> ExecutionView:
        """Stop the named vehicles (all by default); the execution ends when all are stopped."""
        run = self.runs.get(execution_id)
        if run is None:
            rec = await asyncio.to_thread(self.store.get_execution, execution_id)
            if rec is None:
                raise KeyError(f"no execution {execution_id!r}")
            if rec.status == "aborted":
                return self._view_from_record(rec)
            raise ConflictError(f"execution {execution_id} is {rec.status}: nothing to abort")
        if run.status == "aborted" and not vehicles:
            return self.view(run)
        if run.status != "running":
            raise ConflictError(f"execution {execution_id} is {run.status}: nothing to abort")
        known = run.fleet.vehicle_views()
        for i, v in enumerate(vehicles or []):
            if v not in known:
                raise UnknownVehicle(i, v)
        names = set(vehicles or known)
        every = names == set(known)
        how = "PlanControl STOP" if run.fleet.kind == "imc" else "it stops where it is"
        said = names if not every else {v for v, view in known.items() if view.get("status") in ("active", "idle")}
        run.stopped |= names  # a replan gives them no work unless the operator names them
        run.operator_stopped = True
        # every STOP goes at once; the answer comes once they are acknowledged or STOP_ANSWER_S passed
        # (the rest is followed in the background, the view's `stopping` names what is not confirmed)
        command = asyncio.ensure_future(self._commanding(run, run.fleet.hold(None if every else names)))
        finished, _ = await asyncio.wait({command}, timeout=STOP_ANSWER_S)
        self._emit_fleet(run)
        if every and run.status != "running":  # it ended meanwhile (its last part ended as it was stopped)
            return self.view(run)
        self._stopped(run, said, "stopped", f"stopped by the operator ({how})")
        if finished:
            await self._stop_concluded(run, command, every)
        else:
            self._snapshot(run)
            later = asyncio.create_task(self._stop_concluded(run, command, every))
            self._background.add(later)
            later.add_done_callback(self._background.discard)
        return self.view(run)

    async def _stop_concluded(self, run: _Run, command: asyncio.Future[Any], every: bool) -> None:
        """What follows a stop once its STOPs were acknowledged or timed out: a stop of every vehicle
        ends the execution `aborted`."""
        try:
            await command
        except Exception:  # a link that failed under the stop: the parts are stopped in the records
            log.exception("execution %s: stopping", run.id)
        self._emit_fleet(run)
        if not every or run.status != "running":
            self._snapshot(run)
            return
        left = self._tasks_left(run)
        run.message = ("aborted by the operator; the fleet holds its last state"
                       + (f"; tasks not delivered: {', '.join(left)}" if left else ""))
        self._finish(run, "aborted")
        if run.task is not None and not run.task.done() and run.task is not asyncio.current_task():
            run.task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await run.task

    @staticmethod
    async def _commanding(run: _Run, command: Any) -> Any:
        """Await a stop or an abort with the execution's end held off: the parts it ends would
        otherwise end the execution `done` under it."""
        run.commanding += 1
        try:
            return await command
        finally:
            run.commanding -= 1

    def _stopped(self, run: _Run, names: set[str] | list[str], kind: EventKind, words: str | dict[str, str]) -> None:
        """An operator's stop or abort of each named vehicle, as an event."""
        t = round(run.fleet.t, 3)
        for v in sorted(names):
            self._say(run, EventMessage(**self._next(run), kind=kind, vehicle=v, plan_id=run.plan_id, actual_s=t,
                                        sim_time_s=t, message=words[v] if isinstance(words, dict) else words))

    async def _followed(self, execution_id: str, otherwise: str) -> _Run:
        """The run this server follows; KeyError for no such execution, ConflictError (ending in
        `otherwise`) for one that is over and no longer followed here."""
        run = self.runs.get(execution_id)
        if run is None:
            rec = await asyncio.to_thread(self.store.get_execution, execution_id)
            if rec is None:
                raise KeyError(f"no execution {execution_id!r}")
            sep = "" if otherwise.startswith(":") else " "
            raise ConflictError(f"execution {execution_id} is {rec.status} and no longer followed{sep}{otherwise}")
        return run

    async def emergency_abort(self, execution_id: str, vehicles: list[str] | None = None) -> ExecutionView:
        """The emergency: the named vehicles (all by default) are sent IMC Abort (they stop and
        surface) whatever their part's state; each is recorded as an `emergency_abort` event in the
        vehicle's words. All of them: the execution ends `aborted`. An execution no longer followed
        here (over, and the server restarted since) cannot: ConflictError."""
        run = await self._followed(execution_id, "by this server: abort the vehicles from their own console")
        known = run.fleet.vehicle_views()
        for i, v in enumerate(vehicles or []):
            if v not in known:
                raise UnknownVehicle(i, v)
        names = set(vehicles or known)
        every = names == set(known)
        run.stopped |= names
        run.operator_stopped = True
        said = await self._commanding(run, run.fleet.emergency_abort(None if every else names))
        self._emit_fleet(run)
        self._stopped(run, sorted(said), "emergency_abort", {v: f"emergency abort by the operator: {w}"
                                                              for v, w in said.items()})
        if every and run.status == "running":
            run.message = "emergency abort by the operator: every vehicle was sent IMC Abort"
            self._finish(run, "aborted")
            if run.task is not None and not run.task.done() and run.task is not asyncio.current_task():
                run.task.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await run.task
        else:
            self._snapshot(run)
        return self.view(run)

    async def preflight(self, plan_id: str, options: FleetOptions) -> Any:
        """The pre-flight checklist of dispatching the plan with these bindings (nothing sent but an
        EntityList query). KeyError, ConflictError (not solved), BindingError, ValueError (no link)."""
        plan, mission = await asyncio.to_thread(self.load_plan, plan_id)
        return await self.fleets.preflight(plan, mission, options)

    # -- replan ---------------------------------------------------------------------------------
    def takers(self, run: _Run, vehicles: list[str] | None = None) -> set[str]:
        """Who a replan gives work to: `vehicles` when given (UnknownVehicle for one the execution
        does not have), else every vehicle the operator did not stop, abort or send home and whose
        part neither failed nor ran out of battery."""
        views = run.fleet.vehicle_views()
        if vehicles is not None:
            for i, v in enumerate(vehicles):
                if v not in views:
                    raise UnknownVehicle(i, v)
            return set(vehicles)
        return {v for v, x in views.items() if v not in run.stopped and x["status"] not in replanning.OUT_OF_WORK}

    def replan_mission(self, run: _Run, tasks: list[Task] | None = None,
                       vehicles: list[str] | None = None) -> dict[str, Any]:
        """The mission document of the fleet's state now (see the module's docstring)."""
        return replanning.replan_doc(run.fleet, self.takers(run, vehicles), run.stopped, run.task_docs, tasks)[0]

    async def _store_mission(self, mission: Mission) -> str:
        mission_id = "m-" + uuid.uuid4().hex[:12]
        await asyncio.to_thread(self.store.create_mission, mission_id,
                                mission.model_dump(mode="json", by_alias=True, exclude_none=True))
        return mission_id

    async def replan(self, execution_id: str, engine: str = "auto", time_limit_s: float = 10.0,
                     tasks: list[Task] | None = None, vehicles: list[str] | None = None,
                     switch: bool = True) -> PlanOutcome:
        """Plan again from the fleet's state; switch to the plan when solved (unless `switch` is
        False: then it is the execution's proposal, to be confirmed with `adopt`). `vehicles`: who
        takes work (default `takers`). A mission the tasks make invalid raises pydantic's
        ValidationError (the route's 422 naming `tasks`); UnknownVehicle for `vehicles`."""
        return (await self.replan_preview(execution_id, engine, time_limit_s, tasks, vehicles, switch=switch))[0]

    async def replan_preview(self, execution_id: str, engine: str = "auto", time_limit_s: float = 10.0,
                             tasks: list[Task] | None = None, vehicles: list[str] | None = None, *,
                             switch: bool = False) -> tuple[PlanOutcome, dict[str, Any] | None]:
        """`replan`, and the proposal it made (None when it switched or found no plan): the plan, who
        takes work and what each vehicle gets. While a preview waits, the simulated fleet's clock
        waits too (at most PREVIEW_HOLD_S): what it was planned from still holds when confirmed."""
        run = await self._followed(execution_id, ": plan its mission again instead")
        if run.replanning:
            raise ConflictError(f"execution {execution_id} is already replanning")
        takers = self.takers(run, vehicles)
        time_limit_s = min(float(time_limit_s), self.max_time_limit_s)
        run.paused = True
        run.replanning = True
        run.preview_until = None
        self._emit_fleet(run)
        at = run.fleet.t
        status_before = run.status
        try:
            doc, left = replanning.replan_doc(run.fleet, takers, run.stopped, run.task_docs, tasks)
            mission = Mission.model_validate(doc)
            basis = replanning.basis(run.fleet, run.stopped)
            self.planner.ensure_capacity(time_limit_s)  # Busy before anything is stored
            mission_id = await self._store_mission(mission)
            try:
                outcome = await self.planner.plan(mission, mission_id, engine, time_limit_s)
            except BaseException:
                with contextlib.suppress(Exception):
                    await asyncio.to_thread(self.store.delete_mission, mission_id)
                raise
            plan = outcome.plan
            if not switch:
                proposal = None
                if plan.status == "solved" and plan.makespan_s is not None:
                    proposal = self._propose_plan(run, plan, mission, mission_id, at, takers, left, preview=True)
                    run.proposal_basis = basis
                    if run.fleet.kind == "sim" and run.status == "running":
                        run.preview_until = self.clock() + PREVIEW_HOLD_S
                self._snapshot(run)
                return outcome, proposal
            entry = {"at_s": round(at, 3), "plan_id": plan.id, "mission_id": mission_id, "status": plan.status,
                     "engine": plan.engine, "makespan_s": plan.makespan_s, "tasks": len(mission.tasks),
                     "switched": False, "vehicles": sorted(takers),
                     "fleet": {v.id: {"position": list(v.start), "battery_wh": v.battery_wh,
                                      "available": v.available} for v in mission.vehicles}}
            aborted_meanwhile = status_before == "running" and run.status == "aborted"
            refused = None
            if plan.status == "solved" and not aborted_meanwhile:
                try:
                    await self._switch(run, plan, mission, mission_id, takers, left)
                    entry["switched"] = True
                except ValueError as e:  # the fleet cannot follow it: the old plan goes on
                    refused = str(e)
            self._replanned(run, entry, refused or plan.message or (
                f"switched to plan {plan.id}" if entry["switched"] else
                f"no new plan ({plan.status}); the old one goes on"))
            return outcome, None
        finally:
            run.paused = False
            run.replanning = False

    def _replanned(self, run: _Run, entry: dict[str, Any], message: str) -> None:
        run.replans.append(entry)
        t = round(run.fleet.t, 3)
        self._say(run, EventMessage(
            **self._next(run), kind="replanned" if entry["switched"] else "replan_failed",
            **{k: v for k, v in entry.items() if k not in ("fleet", "vehicles")}, sim_time_s=t, actual_s=t,
            message=message))
        self._snapshot(run)

    def _propose_plan(self, run: _Run, plan: PlanDocument, mission: Mission, mission_id: str, at: float,
                      takers: set[str], left: list[dict[str, str]], *, preview: bool) -> dict[str, Any]:
        """The plan as the execution's proposal (said as a `proposal` message), naming what each
        vehicle gets."""
        assert plan.makespan_s is not None
        predicted = run.prediction.get("predicted_makespan_s")
        end = at + plan.makespan_s
        assignments = replanning.assignments(run.fleet, plan, mission, takers)
        gets = replanning.gets_text(assignments, left)
        msg = ProposalMessage(
            **self._next(run), at_s=round(at, 3), plan_id=plan.id, mission_id=mission_id,
            makespan_s=plan.makespan_s, predicted_end_s=round(end, 3), current_predicted_end_s=predicted,
            gain_s=round(predicted - end, 3) if predicted is not None else None,
            message=(f"a replan from {at:.0f} s would end at {end:.0f} s"
                     + (f" (the current plan is predicted to end at {predicted:.0f} s)"
                        if predicted is not None and not preview else "") + f": {gets}"),
            preview=preview, vehicles=sorted(takers), assignments=assignments, left=left)
        run.proposal = msg.model_dump(exclude={"type", "execution_id", "seq"})
        self._say(run, msg)
        return run.proposal

    async def adopt(self, execution_id: str, plan_id: str) -> ExecutionView:
        """Switch to the execution's proposal `plan_id` (a preview, or one made at an alert), to the
        vehicles it names. ConflictError when it is not the latest proposal, or the fleet moved on
        since it was planned (data delivered or gathered, a vehicle stopped or failed): preview again."""
        run = await self._followed(execution_id, ": plan its mission again instead")
        p = run.proposal
        if p is None or p["plan_id"] != plan_id:
            latest = f"its latest is {p['plan_id']}" if p is not None else "it has none"
            raise ConflictError(f"plan {plan_id} is not execution {execution_id}'s latest proposal ({latest}): "
                                "preview again")
        if run.replanning:
            raise ConflictError(f"execution {execution_id} is replanning")
        now = replanning.basis(run.fleet, run.stopped)
        then = run.proposal_basis
        if then is not None and now != then:
            what = [k for k in now if now[k] != then.get(k)]
            raise ConflictError(f"the fleet moved on since plan {plan_id} was made at {p['at_s']:.0f} s (changed: "
                                f"{', '.join(what)}): preview again")
        plan, mission = await asyncio.to_thread(self.load_plan, plan_id)
        takers = set(p.get("vehicles") or ()) or {v.id for v in mission.vehicles if v.available}
        left = [dict(x) for x in p.get("left") or []]
        entry = {"at_s": p["at_s"], "plan_id": plan.id, "mission_id": p["mission_id"], "status": plan.status,
                 "engine": plan.engine, "makespan_s": plan.makespan_s, "tasks": len(mission.tasks), "switched": False,
                 "vehicles": sorted(takers),
                 "fleet": {v.id: {"position": list(v.start), "battery_wh": v.battery_wh, "available": v.available}
                           for v in mission.vehicles}}
        run.replanning = True
        try:
            await self._switch(run, plan, mission, p["mission_id"], takers, left)
        except ValueError as e:
            raise ConflictError(f"the fleet cannot follow plan {plan_id}: {e}") from None
        finally:
            run.replanning = False
        entry["switched"] = True
        run.proposal, run.proposal_basis, run.preview_until = None, None, None
        self._replanned(run, entry, f"switched to plan {plan.id}, confirmed by the operator")
        return self.view(run)

    async def dismiss(self, execution_id: str) -> ExecutionView:
        """Drop the execution's proposal (the simulated fleet waiting for it goes on)."""
        run = await self._followed(execution_id, "")
        run.proposal, run.proposal_basis, run.preview_until = None, None, None
        self._snapshot(run)
        return self.view(run)

    async def _switch(self, run: _Run, plan: PlanDocument, mission: Mission, mission_id: str,
                      takers: set[str] | None = None, left: list[dict[str, str]] | None = None) -> None:
        everyone = set(run.fleet.vehicle_views())
        given = None if takers is None or takers >= everyone else takers
        await run.fleet.switch_plan(plan, mission, given)
        self._emit_fleet(run)
        run.plan_id = plan.id
        run.mission_id = mission_id
        run.alert_level.clear()
        run.prediction = {}
        run.message = None
        run.stopped -= takers or everyone  # the operator chose them: they work again
        _keep_task_docs(run, mission)
        # the execution's tasks now: what was delivered, the new mission's, the data left on board
        run.tasks = run.fleet.delivered() | {t.id for t in mission.tasks} | {x["task"] for x in left or []}
        self._resume_loop(run)

    def _resume_loop(self, run: _Run) -> None:
        if run.status != "running":  # an aborted execution goes on with the new plan
            run.status = "running"
            run.done_message = None
            run.task = asyncio.create_task(self._loop(run), name=f"execution-{run.id}")

    # -- bring it home --------------------------------------------------------------------------
    async def bring_home(self, execution_id: str, vehicle: str) -> ExecutionView:
        """Send a stopped or failed vehicle its own plan to its depot (round the chart's keep-out
        areas), delivering the data it holds there; the others go on with their parts, and the
        execution follows it to the end of that plan. KeyError for a vehicle it does not have;
        ConflictError when it still runs its part, has an empty battery, or the way home breaks the
        mission's rules; DispatchError when the vehicle refuses it."""
        run = await self._followed(execution_id, ": bring it home from its own console")
        fleet = run.fleet
        views = fleet.vehicle_views()
        if vehicle not in views:
            raise KeyError(f"no vehicle {vehicle!r} in execution {execution_id}")
        status = views[vehicle]["status"]
        if status == "active":
            raise ConflictError(f"{vehicle} is running " + ("its way home already" if vehicle in run.stopped
                                                           else "its part: stop it first"))
        if status == "battery_empty" or fleet.battery_wh(vehicle) <= 1e-3:
            raise ConflictError(f"{vehicle}'s battery is empty: it cannot be brought home")
        if run.replanning:
            raise ConflictError(f"execution {execution_id} is replanning")
        doc, held = replanning.home_doc(fleet, vehicle, run.task_docs)
        mission = Mission.model_validate(doc)
        mission_id = await self._store_mission(mission)
        try:
            plan = await asyncio.to_thread(home_plan, mission, vehicle, new_plan_id(), mission_id)
        except NoWayHome as e:
            with contextlib.suppress(Exception):
                await asyncio.to_thread(self.store.delete_mission, mission_id)
            raise ConflictError(str(e)) from None
        await asyncio.to_thread(self.store.save_plan, plan.model_dump(mode="json", by_alias=True))
        try:
            await fleet.switch_plan(plan, mission, {vehicle}, home=True)
        except ValueError as e:
            raise ConflictError(f"{vehicle} cannot follow its way home: {e}") from None
        finally:
            self._emit_fleet(run)
        run.stopped.add(vehicle)  # on its way home: a replan gives it no work unless named
        t = round(fleet.t, 3)
        home = plan.steps[-1].to if plan.steps else "its depot"
        self._say(run, EventMessage(**self._next(run), kind="home", vehicle=vehicle, plan_id=plan.id,
                                    mission_id=mission_id, makespan_s=plan.makespan_s, tasks=len(held),
                                    actual_s=t, sim_time_s=t,
                                    message=f"{vehicle} sent home to {home} (plan {plan.id}, "
                                            f"{plan.makespan_s or 0:.0f} s)"
                                            + (f", delivering {', '.join(held)}" if held else "")))
        self._resume_loop(run)
        self._snapshot(run)
        return self.view(run)

    # -- robustness -----------------------------------------------------------------------------
    def evaluate(self, plan: PlanDocument, mission: Mission, runs: int = 50, seeds: list[int] | None = None,
                 sea: str = "realistic", deadline_s: float | None = None, *, timed: bool = False,
                 padding_s: float = 0.0) -> dict[str, Any]:
        """Monte-Carlo robustness of a plan (no real time; blocking): see `robustness.evaluate`."""
        rep = robustness.evaluate(plan, mission, runs=runs, seeds=seeds, sea=sea, deadline_s=deadline_s,
                                  timed=timed, padding_s=padding_s)
        rep["learnt_factors"] = self.learner.factors()
        return rep
