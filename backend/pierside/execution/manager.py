"""Executions: a simulated fleet running a stored plan in (scaled) real time, replanning, robustness.

One asyncio task per running execution advances the simulator so that `time_scale` simulated
seconds pass per real second (fixed sim steps of `simulator.DEFAULT_DT_S`; at most ~25 ms of
stepping per 50 ms tick, so a busy simulation slips rather than starving the server; the slip
is reported as `lag_s`). Everything it says goes on the bus topic `execution:<id>`:

- `state`: the contract's vehicles map and sim_time_s, every 2 s of simulated time but at most
  5 times per real second (a modem's rate, and what a console can draw);
- `event`: a step started, ended (with planned and actual times and the difference), was
  abandoned (abort, replan, empty battery); also `replanned`, `replan_failed`, `battery_empty`;
- `alert`: a vehicle's predicted delay (its remaining steps at the durations seen so far in this
  execution, the robustness priors until there are 3 of a kind) passed the operator's threshold
  `alert_delay_s` (again at 2x, 3x, ...);
- `done`: the execution ended (status done or aborted), with the discrepancy table.

Events and alerts are persisted (`store.append_events`, about twice a second and at every end);
a snapshot (vehicles, every step's record, plans, parameters) is saved every 2 real seconds and
at every change of status, so a reader never depends on the process that ran it.

Restart (`startup`): an execution the store still says is `running` was left by a process that
died. We mark it `interrupted`, keeping its last persisted snapshot and events: nothing that was
persisted is lost and nothing is replayed. (Resuming would need the simulator's full internal
state, including its random streams; a restarted sim would silently diverge.) `shutdown` does the
same, orderly, for the executions running at that moment.

Replanning (`replan`): the simulated clock is paused while the planner runs (the fleet waits
where it is), the new mission is built from the fleet's state at that instant, and when a plan
is found every vehicle switches to it; if none is found the old plan continues. Choices:

- an action in progress is abandoned (a survey is redone whole, a sample again, a communicate
  again): the contract's plans start every vehicle at t = 0 and data counts only for a finished
  action, so finishing it first would need per-vehicle start times the plan format lacks;
- positions and batteries are the fleet's now (batteries rounded down to the mWh); a vehicle with
  an empty battery is marked unavailable;
- tasks whose data was delivered are removed; tasks `tasks` replaces are the remaining ones;
- data held but not delivered stays a task of the new mission, said in the contract's own terms:
  a sample task pinned to its holder (`held_by`) at the holder's position, lasting a millisecond,
  so the plan only carries the data home and communicates it; this holds even when `tasks`
  replaces the remaining ones. Any checker of the contract's rules accepts such a plan.
"""

from __future__ import annotations

import asyncio
import contextlib
import importlib
import inspect
import logging
import math
import re
import time
import uuid
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

from ..core.planner import PlanOutcome, new_plan_id
from ..models.mission import Mission
from ..models.plan import PlanDocument
from ..store.base import ExecutionRecord
from . import robustness
from .sea import SEA_STATES, Sea
from .simulator import DEFAULT_DT_S, FleetSimulator, StepRecord, discrepancy_table

log = logging.getLogger("pierside.execution")

TICK_S = 0.05
STEP_BUDGET_S = 0.025
STATE_SIM_S = 2.0
STATE_REAL_S = 0.2
PERSIST_EVENTS_S = 0.5
PERSIST_STATE_S = 2.0
PREDICT_REAL_S = 0.5
MAX_TIME_SCALE = 10_000.0
MAX_RUNNING = 32
DEFAULT_ALERT_DELAY_S = 600.0
# a replan proposal per alert, at most this often in simulated time, planned this quickly
PROPOSAL_EVERY_SIM_S = 600.0
PROPOSAL_TIME_LIMIT_S = 3.0
# a held task's hand-over: long enough to be a real step, short enough to cost nothing
HELD_SAMPLE_S = 0.001


class ConflictError(ValueError):
    """The request does not fit the execution's or the plan's state (HTTP 409)."""


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def _topic(eid: str) -> str:
    return f"execution:{eid}"


@dataclass
class _Run:
    id: str
    plan_id: str
    original_plan_id: str
    mission_id: str
    sim: FleetSimulator
    time_scale: float
    seed: int
    sea: str
    timed: bool
    padding_s: float
    alert_delay_s: float
    created_at: str
    status: str = "running"
    message: str | None = None
    task: asyncio.Task[None] | None = None
    paused: bool = False
    replanning: bool = False
    pending_events: list[dict[str, Any]] = field(default_factory=list)
    seq: int = 0
    alert_level: dict[str, int] = field(default_factory=dict)
    alerts: list[dict[str, Any]] = field(default_factory=list)
    replans: list[dict[str, Any]] = field(default_factory=list)
    prediction: dict[str, Any] = field(default_factory=dict)
    lag_s: float = 0.0
    updated_at: str = ""
    finished_at_s: float | None = None
    proposal: dict[str, Any] | None = None
    proposing: bool = False


class ExecutionManager:
    def __init__(self, state: Any, *, propose_on_alert: bool = True) -> None:
        self.state = state
        self.runs: dict[str, _Run] = {}
        self.propose_on_alert = propose_on_alert
        self._background: set[asyncio.Task[None]] = set()

    @property
    def store(self) -> Any:
        return self.state.store

    @property
    def bus(self) -> Any:
        return self.state.bus

    # -- lifecycle ------------------------------------------------------------------------------
    async def startup(self) -> int:
        """Executions left `running` by a previous process -> `interrupted` (their last snapshot kept)."""
        n = 0
        for rec in self.store.list_executions(status="running"):
            st = dict(rec.state)
            st["message"] = "interrupted: the server stopped while this execution ran; its last snapshot is kept"
            st["interrupted_at"] = _now()
            self.store.save_execution(ExecutionRecord(rec.id, rec.plan_id, "interrupted", st, rec.created_at, _now()))
            n += 1
        if n:
            log.info("marked %d execution(s) interrupted", n)
        return n

    async def shutdown(self) -> None:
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
                run.status = "interrupted"
                run.message = "interrupted: the server shut down while this execution ran"
                self._drain(run)
                self._emit_other(run, "done", {"status": run.status, "sim_time_s": round(run.sim.t, 3),
                                               "discrepancy": run.sim.discrepancy(), "message": run.message})
            with contextlib.suppress(Exception):
                self._persist(run, events=True)
        self.runs.clear()

    # -- loading ------------------------------------------------------------------------------
    def load_plan(self, plan_id: str) -> tuple[PlanDocument, Mission]:
        """The stored plan and its mission. KeyError: unknown plan (or mission gone)."""
        doc = self.store.get_plan(plan_id)
        if doc is None:
            raise KeyError(f"no plan {plan_id!r}")
        if doc.get("status") != "solved":
            raise ConflictError(f"plan {plan_id} is {doc.get('status')}: only a solved plan can be executed, "
                                "evaluated or exported")
        plan = PlanDocument.model_validate(doc)
        mrec = self.store.get_mission(plan.mission_id)
        if mrec is None:
            raise KeyError(f"the mission {plan.mission_id!r} of plan {plan_id!r} is gone")
        return plan, Mission.model_validate(mrec.doc)

    # -- start ----------------------------------------------------------------------------------
    async def start(self, plan_id: str, time_scale: float = 60.0, seed: int = 1, sea: str = "realistic", *,
                    alert_delay_s: float = DEFAULT_ALERT_DELAY_S, timed: bool = False,
                    padding_s: float = 0.0) -> dict[str, Any]:
        if not (0 < float(time_scale) <= MAX_TIME_SCALE) or not math.isfinite(float(time_scale)):
            raise ValueError(f"time_scale must be in (0, {MAX_TIME_SCALE:g}]")
        if sea not in SEA_STATES:
            raise ValueError(f"sea must be one of {', '.join(SEA_STATES)}")
        if padding_s < 0 or alert_delay_s <= 0:
            raise ValueError("padding_s must be >= 0 and alert_delay_s > 0")
        plan, mission = self.load_plan(plan_id)
        if plan.status != "solved":
            raise ConflictError(f"plan {plan_id} is {plan.status}: only a solved plan can be executed")
        if sum(1 for r in self.runs.values() if r.status == "running") >= MAX_RUNNING:
            raise ConflictError(f"{MAX_RUNNING} executions are running already; abort one first")
        sim = FleetSimulator(plan, mission, sea=Sea(sea, int(seed)), seed=int(seed), timed=timed,
                             padding_s=padding_s, dt=DEFAULT_DT_S)
        eid = "x-" + uuid.uuid4().hex[:12]
        t = _now()
        run = _Run(id=eid, plan_id=plan.id, original_plan_id=plan.id, mission_id=plan.mission_id, sim=sim,
                   time_scale=float(time_scale), seed=int(seed), sea=sea, timed=bool(timed),
                   padding_s=float(padding_s), alert_delay_s=float(alert_delay_s), created_at=t, updated_at=t)
        self.runs[eid] = run
        self._persist(run)
        run.task = asyncio.create_task(self._loop(run), name=f"execution-{eid}")
        return self.view(run)

    # -- the loop -------------------------------------------------------------------------------
    async def _loop(self, run: _Run) -> None:
        sim = run.sim
        base_real, base_sim = time.monotonic(), sim.t
        last_state_real = -1e9
        last_state_sim = -1e9
        last_events_real = last_persist_real = last_predict_real = time.monotonic()
        try:
            self._publish_state(run)
            last_state_real, last_state_sim = time.monotonic(), sim.t
            while run.status == "running":
                await asyncio.sleep(TICK_S)
                if run.status != "running":
                    break
                now = time.monotonic()
                if run.paused:
                    base_real, base_sim = now, sim.t
                    continue
                target = base_sim + (now - base_real) * run.time_scale
                t_budget = time.perf_counter() + STEP_BUDGET_S
                n = 0
                while sim.t + sim.dt <= target + 1e-9 and not sim.done:
                    sim.step()
                    n += 1
                    if n % 32 == 0 and time.perf_counter() > t_budget:
                        break
                behind = target - sim.t
                run.lag_s = round(max(0.0, behind) / run.time_scale, 3)
                if behind > 50 * sim.dt:  # cannot keep up: slip instead of bursting later
                    base_real, base_sim = now, sim.t
                evs = sim.drain_events()
                ended = any(e["kind"] in ("end", "abandoned") for e in evs)
                self._emit(run, evs)
                if ended or now - last_predict_real >= PREDICT_REAL_S or sim.done:
                    self._check_alerts(run)
                    last_predict_real = now
                if sim.done:
                    self._finish(run, "done")
                    break
                if sim.t - last_state_sim >= STATE_SIM_S and now - last_state_real >= STATE_REAL_S:
                    self._publish_state(run)
                    last_state_real, last_state_sim = now, sim.t
                if now - last_events_real >= PERSIST_EVENTS_S:
                    self._flush_events(run)
                    last_events_real = now
                if now - last_persist_real >= PERSIST_STATE_S:
                    self._persist(run)
                    last_persist_real = now
        except asyncio.CancelledError:
            raise
        except Exception as e:  # a simulator bug must not kill the server; say so in the execution
            log.exception("execution %s failed", run.id)
            run.message = f"the simulator failed: {type(e).__name__}: {e}"
            with contextlib.suppress(Exception):
                self._finish(run, "aborted")

    def _emit(self, run: _Run, evs: list[dict[str, Any]]) -> None:
        topic = _topic(run.id)
        for e in evs:
            doc = {"type": "event", **e}
            run.pending_events.append(doc)
            run.seq += 1
            self.bus.publish(topic, {**doc, "execution_id": run.id, "seq": run.seq})

    def _emit_other(self, run: _Run, type_: str, body: dict[str, Any]) -> None:
        doc = {"type": type_, **body}
        run.pending_events.append(doc)
        run.seq += 1
        self.bus.publish(_topic(run.id), {**doc, "execution_id": run.id, "seq": run.seq})

    def _check_alerts(self, run: _Run) -> None:
        sim = run.sim
        factors = robustness.live_factors(sim.records.values())
        pred = sim.predict(factors)
        pred["factors"] = {k: round(v, 4) for k, v in factors.items()}
        run.prediction = pred
        thr = run.alert_delay_s
        for vid, p in pred["vehicles"].items():
            delay = p["predicted_delay_s"]
            level = int(delay // thr) if delay >= thr else 0
            prev = run.alert_level.get(vid, 0)
            if level > prev:
                alert = {"vehicle": vid, "predicted_delay_s": delay, "threshold_s": thr,
                         "predicted_end_s": p["predicted_end_s"], "planned_end_s": p["planned_end_s"],
                         "predicted_makespan_s": pred["predicted_makespan_s"],
                         "planned_makespan_s": pred["planned_makespan_s"], "sim_time_s": round(sim.t, 3),
                         "plan_id": run.plan_id,
                         "message": f"{vid} is predicted {delay:.0f} s late (threshold {thr:.0f} s)"}
                run.alerts.append(alert)
                run.alerts = run.alerts[-50:]
                self._emit_other(run, "alert", alert)
                self._maybe_propose(run)
            if level != prev and (level > prev or delay < 0.8 * thr * max(prev, 1)):
                run.alert_level[vid] = level

    def _maybe_propose(self, run: _Run) -> None:
        """An alert comes with a replan ready to look at: planned from the fleet's state at the
        alert, stored, but not switched to (the operator decides; `replan` plans afresh then)."""
        if run.proposing or run.replanning or run.status != "running" or not self.propose_on_alert:
            return
        last = run.proposal.get("at_s") if run.proposal else None
        if last is not None and run.sim.t - last < PROPOSAL_EVERY_SIM_S:
            return
        run.proposing = True
        task = asyncio.get_running_loop().create_task(self._propose(run))
        self._background.add(task)
        task.add_done_callback(self._background.discard)

    async def _propose(self, run: _Run) -> None:
        try:
            at = run.sim.t
            predicted = (run.prediction or {}).get("predicted_makespan_s")
            mission = Mission.model_validate(self.replan_mission(run))
            ensure = getattr(self.state.pool, "ensure_capacity", None)
            if ensure is not None:
                ensure(PROPOSAL_TIME_LIMIT_S)
            mission_id = "m-" + uuid.uuid4().hex[:12]
            self.store.create_mission(mission_id, mission.model_dump(mode="json", by_alias=True, exclude_none=True))
            plan = (await self._plan(mission, mission_id, "auto", PROPOSAL_TIME_LIMIT_S)).plan
            if plan.status != "solved" or plan.makespan_s is None:
                return
            end = at + plan.makespan_s
            run.proposal = {
                "at_s": round(at, 3), "plan_id": plan.id, "mission_id": mission_id, "makespan_s": plan.makespan_s,
                "predicted_end_s": round(end, 3), "current_predicted_end_s": predicted,
                "gain_s": round(predicted - end, 3) if predicted is not None else None,
                "message": (f"a replan from {at:.0f} s would end at {end:.0f} s"
                            + (f" (the current plan is predicted to end at {predicted:.0f} s)"
                               if predicted is not None else "")),
            }
            self._emit_other(run, "proposal", run.proposal)
        except Exception as e:  # busy planner, a mission that cannot be built: no proposal, no harm
            log.info("no replan proposal for %s: %s", run.id, e)
        finally:
            run.proposing = False

    def _publish_state(self, run: _Run) -> None:
        sim = run.sim
        msg = {"type": "state", "execution_id": run.id, "status": run.status, "sim_time_s": round(sim.t, 3),
               "vehicles": sim.vehicle_views(), "progress": sim.progress(), "plan_id": run.plan_id,
               "predicted_delay_s": run.prediction.get("predicted_delay_s"), "replanning": run.replanning}
        self.bus.publish(_topic(run.id), msg)

    def _finish(self, run: _Run, status: str) -> None:
        sim = run.sim
        self._emit(run, sim.drain_events())
        run.status = status
        run.finished_at_s = sim.t
        run.updated_at = _now()
        self._check_alerts(run)
        body = {"status": status, "sim_time_s": round(sim.t, 3), "makespan_s": round(sim.actual_makespan(), 3),
                "planned_makespan_s": round(sim.planned_makespan(), 3), "discrepancy": sim.discrepancy(),
                "delivered_tasks": sorted(sim.delivered()), "message": run.message}
        self._publish_state(run)
        self._emit_other(run, "done", body)
        self._persist(run, events=True)

    # -- persistence ----------------------------------------------------------------------------
    def _flush_events(self, run: _Run) -> None:
        if run.pending_events:
            evs, run.pending_events = run.pending_events, []
            try:
                self.store.append_events(run.id, evs)
            except Exception:
                run.pending_events = evs + run.pending_events
                raise

    def _persist(self, run: _Run, *, events: bool = True) -> None:
        if events:
            self._flush_events(run)
        run.updated_at = _now()
        self.store.save_execution(ExecutionRecord(run.id, run.plan_id, run.status, self._state_doc(run),
                                                  run.created_at, run.updated_at))

    def _drain(self, run: _Run) -> None:
        self._emit(run, run.sim.drain_events())

    def _state_doc(self, run: _Run) -> dict[str, Any]:
        snap = run.sim.snapshot()
        return {
            **snap,
            "original_plan_id": run.original_plan_id,
            "mission_id": run.mission_id,
            "time_scale": run.time_scale, "seed": run.seed, "sea": run.sea, "timed": run.timed,
            "padding_s": run.padding_s, "alert_delay_s": run.alert_delay_s,
            "message": run.message, "alerts": run.alerts[-20:], "replans": run.replans, "proposal": run.proposal,
            "prediction": {k: v for k, v in run.prediction.items() if k != "vehicles"},
            "planned_makespan_s": round(run.sim.planned_makespan(), 3),
            "actual_makespan_s": round(run.sim.actual_makespan(), 3) if run.status != "running" else None,
            "delivered_tasks": sorted(run.sim.delivered()),
            "progress": run.sim.progress(),
        }

    # -- reading --------------------------------------------------------------------------------
    def view(self, run: _Run, *, steps: bool = False) -> dict[str, Any]:
        sim = run.sim
        pred = run.prediction or sim.predict(robustness.live_factors(sim.records.values()))
        out = {
            "id": run.id, "plan_id": run.plan_id, "original_plan_id": run.original_plan_id,
            "mission_id": run.mission_id, "status": run.status, "sim_time_s": round(sim.t, 3),
            "vehicles": sim.vehicle_views(), "discrepancy": sim.discrepancy(),
            "time_scale": run.time_scale, "seed": run.seed, "sea": run.sea, "timed": run.timed,
            "padding_s": run.padding_s, "alert_delay_s": run.alert_delay_s,
            "progress": sim.progress(), "delivered_tasks": sorted(sim.delivered()),
            "held_tasks": {k: sorted(v) for k, v in sim.held().items() if v},
            "planned_makespan_s": round(sim.planned_makespan(), 3),
            "predicted_makespan_s": pred.get("predicted_makespan_s"),
            "predicted_delay_s": pred.get("predicted_delay_s"),
            "actual_makespan_s": round(sim.actual_makespan(), 3) if run.status != "running" else None,
            "plans": list(sim.plans), "replans": run.replans, "replanning": run.replanning,
            "alerts": run.alerts[-20:], "lag_s": run.lag_s, "message": run.message,
            "proposal": run.proposal,
            "created_at": run.created_at, "updated_at": run.updated_at,
        }
        if steps:
            out["steps"] = [r.to_dict() for r in sim.records.values()]
        return out

    @staticmethod
    def _view_from_record(rec: ExecutionRecord, *, steps: bool = False) -> dict[str, Any]:
        st = rec.state or {}
        records = st.get("records") or []
        out = {
            "id": rec.id, "plan_id": rec.plan_id, "original_plan_id": st.get("original_plan_id", rec.plan_id),
            "mission_id": st.get("mission_id"), "status": rec.status, "sim_time_s": st.get("sim_time_s", 0.0),
            "vehicles": st.get("vehicles") or {}, "discrepancy": discrepancy_table(records),
            "time_scale": st.get("time_scale"), "seed": st.get("seed"), "sea": st.get("sea"),
            "timed": st.get("timed", False), "padding_s": st.get("padding_s", 0.0),
            "alert_delay_s": st.get("alert_delay_s"), "progress": st.get("progress"),
            "delivered_tasks": st.get("delivered_tasks") or [],
            "held_tasks": {k: v.get("holding") for k, v in (st.get("vehicles") or {}).items() if v.get("holding")},
            "planned_makespan_s": st.get("planned_makespan_s"),
            "predicted_makespan_s": (st.get("prediction") or {}).get("predicted_makespan_s"),
            "predicted_delay_s": (st.get("prediction") or {}).get("predicted_delay_s"),
            "actual_makespan_s": st.get("actual_makespan_s"),
            "plans": st.get("plans") or [], "replans": st.get("replans") or [], "replanning": False,
            "alerts": st.get("alerts") or [], "lag_s": 0.0, "message": st.get("message"),
            "proposal": st.get("proposal"),
            "created_at": rec.created_at, "updated_at": rec.updated_at,
        }
        if steps:
            out["steps"] = records
        return out

    def get(self, execution_id: str, *, steps: bool = False) -> dict[str, Any]:
        run = self.runs.get(execution_id)
        if run is not None:
            return self.view(run, steps=steps)
        rec = self.store.get_execution(execution_id)
        if rec is None:
            raise KeyError(f"no execution {execution_id!r}")
        return self._view_from_record(rec, steps=steps)

    def list(self, status: str | None = None) -> list[dict[str, Any]]:
        out = []
        for rec in self.store.list_executions(status=None):
            run = self.runs.get(rec.id)
            st = rec.state or {}
            item = {
                "id": rec.id, "plan_id": run.plan_id if run else rec.plan_id,
                "status": run.status if run else rec.status,
                "sim_time_s": round(run.sim.t, 3) if run else st.get("sim_time_s"),
                "sea": st.get("sea"), "time_scale": st.get("time_scale"), "seed": st.get("seed"),
                "progress": run.sim.progress() if run else st.get("progress"),
                "created_at": rec.created_at, "updated_at": run.updated_at if run else rec.updated_at,
            }
            if status is None or item["status"] == status:
                out.append(item)
        out.sort(key=lambda x: x["created_at"], reverse=True)
        return out

    def events(self, execution_id: str, after: int = 0, limit: int = 10000) -> list[dict[str, Any]]:
        run = self.runs.get(execution_id)
        if run is not None:
            self._flush_events(run)
        elif self.store.get_execution(execution_id) is None:
            raise KeyError(f"no execution {execution_id!r}")
        return self.store.list_events(execution_id, after=after, limit=limit)

    def exists(self, execution_id: str) -> bool:
        return execution_id in self.runs or self.store.get_execution(execution_id) is not None

    def is_live(self, execution_id: str) -> bool:
        run = self.runs.get(execution_id)
        return run is not None and run.status == "running"

    # -- abort ----------------------------------------------------------------------------------
    async def abort(self, execution_id: str) -> dict[str, Any]:
        run = self.runs.get(execution_id)
        if run is None:
            rec = self.store.get_execution(execution_id)
            if rec is None:
                raise KeyError(f"no execution {execution_id!r}")
            if rec.status == "aborted":
                return self._view_from_record(rec)
            raise ConflictError(f"execution {execution_id} is {rec.status}: nothing to abort")
        if run.status == "aborted":
            return self.view(run)
        if run.status != "running":
            raise ConflictError(f"execution {execution_id} is {run.status}: nothing to abort")
        run.sim.hold()
        run.message = "aborted by the operator; the fleet holds its last state"
        self._finish(run, "aborted")
        if run.task is not None and not run.task.done() and run.task is not asyncio.current_task():
            run.task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await run.task
        return self.view(run)

    # -- replan ---------------------------------------------------------------------------------
    def replan_mission(self, run: _Run, tasks: list[Any] | None = None) -> dict[str, Any]:
        """The mission document of the fleet's state now (see the module's docstring)."""
        sim = run.sim
        m = sim.mission
        doc = m.model_dump(mode="json", by_alias=True, exclude_none=True)
        delivered = sim.delivered()
        held = sim.held()
        held_any = set().union(*held.values()) if held else set()
        for v in doc["vehicles"]:
            sv = sim.vehicles[v["id"]]
            lon, lat = sim.lonlat(v["id"])
            v["position"] = [round(lon, 8), round(lat, 8)]
            v["battery_wh"] = max(0.0, math.floor(sv.battery * 1000.0) / 1000.0)
            if sv.status == "battery_empty" or sv.battery <= 1e-3:
                v["available"] = False
        old = {t.id: t.model_dump(mode="json", exclude_none=True) for t in m.tasks}
        positions = {v["id"]: v["position"] for v in doc["vehicles"]}
        for vid, tids in held.items():
            for tid in sorted(tids - delivered):
                if tid in old:
                    # on board already: an instantaneous hand-over where the holder is (SampleTask.held_by)
                    old[tid] = {"id": tid, "type": "sample", "payload": old[tid]["payload"],
                                "point": positions[vid], "duration_s": HELD_SAMPLE_S, "held_by": vid}
        if tasks is None:
            new_tasks = [d for tid, d in old.items() if tid not in delivered]
        else:
            new_tasks = [t.model_dump(mode="json", exclude_none=True) if hasattr(t, "model_dump") else dict(t)
                         for t in tasks]
            given = {t.get("id") for t in new_tasks}
            # data held on board must still be delivered, whatever replaces the remaining tasks
            new_tasks += [old[tid] for tid in sorted(held_any - delivered) if tid in old and tid not in given]
        doc["tasks"] = new_tasks
        base = re.sub(r"\s*\(replan at \d+ s\)$", "", m.name)[:170]
        doc["name"] = f"{base} (replan at {int(sim.t)} s)"
        return doc

    async def _plan(self, mission: Mission, mission_id: str, engine: str, time_limit_s: float) -> PlanOutcome:
        try:
            planning = importlib.import_module("pierside.api.planning")
            run_plan = getattr(planning, "run_plan", None)
        except ImportError:
            run_plan = None
        if run_plan is not None:
            res = run_plan(self.state, mission=mission, mission_id=mission_id, engine=engine,
                           time_limit_s=time_limit_s)
            if inspect.isawaitable(res):
                res = await res
            return res
        outcome = await self.state.pool.solve(mission, engine=engine, time_limit_s=time_limit_s,
                                              mission_id=mission_id, plan_id=new_plan_id())
        self.store.save_plan(outcome.plan.model_dump(mode="json", by_alias=True), outcome.pddl)
        return outcome

    async def replan(self, execution_id: str, engine: str = "auto", time_limit_s: float = 10.0,
                     tasks: list[Any] | None = None) -> PlanOutcome:
        run = self.runs.get(execution_id)
        if run is None:
            rec = self.store.get_execution(execution_id)
            if rec is None:
                raise KeyError(f"no execution {execution_id!r}")
            raise ConflictError(f"execution {execution_id} is {rec.status} and no longer simulated: "
                                "plan its mission again instead")
        if run.replanning:
            raise ConflictError(f"execution {execution_id} is already replanning")
        limit = float(getattr(self.state.settings, "max_time_limit_s", 300.0) or 300.0)
        time_limit_s = min(float(time_limit_s), limit)
        run.paused = True
        run.replanning = True
        self._emit(run, run.sim.drain_events())
        at = run.sim.t
        status_before = run.status
        try:
            doc = self.replan_mission(run, tasks)
            mission = Mission.model_validate(doc)  # a ValidationError is a ValueError: 422
            ensure = getattr(self.state.pool, "ensure_capacity", None)
            if ensure is not None:
                ensure(time_limit_s)  # Busy before anything is stored
            mission_id = "m-" + uuid.uuid4().hex[:12]
            self.store.create_mission(mission_id, mission.model_dump(mode="json", by_alias=True, exclude_none=True))
            try:
                outcome = await self._plan(mission, mission_id, engine, time_limit_s)
            except BaseException:
                with contextlib.suppress(Exception):
                    self.store.delete_mission(mission_id)
                raise
            plan = outcome.plan
            entry = {"at_s": round(at, 3), "plan_id": plan.id, "mission_id": mission_id, "status": plan.status,
                     "engine": plan.engine, "makespan_s": plan.makespan_s, "tasks": len(mission.tasks),
                     "switched": False,
                     "fleet": {v.id: {"position": list(v.start), "battery_wh": v.battery_wh,
                                      "available": v.available} for v in mission.vehicles}}
            aborted_meanwhile = status_before == "running" and run.status == "aborted"
            if plan.status == "solved" and not aborted_meanwhile:
                self._switch(run, plan, mission, mission_id)
                entry["switched"] = True
            run.replans.append(entry)
            self._emit_other(run, "event",
                             {"kind": "replanned" if entry["switched"] else "replan_failed",
                              **{k: v for k, v in entry.items() if k != "fleet"}, "sim_time_s": round(run.sim.t, 3),
                              "actual_s": round(run.sim.t, 3),
                              "message": plan.message or (f"switched to plan {plan.id}" if entry["switched"]
                                                          else f"no new plan ({plan.status}); the old one goes on")})
            self._persist(run)
            return outcome
        finally:
            run.paused = False
            run.replanning = False

    def _switch(self, run: _Run, plan: PlanDocument, mission: Mission, mission_id: str) -> None:
        sim = run.sim
        sim.switch_plan(plan, mission)
        for v in sim.vehicles.values():  # a vehicle stopped by an abort resumes on the new plan
            if v.status == "aborted":
                v.status = "active" if v.queue else "done"
        self._emit(run, sim.drain_events())
        run.plan_id = plan.id
        run.mission_id = mission_id
        run.alert_level.clear()
        run.prediction = {}
        run.message = None
        if run.status != "running":
            run.status = "running"
            run.finished_at_s = None
            run.task = asyncio.create_task(self._loop(run), name=f"execution-{run.id}")

    # -- robustness -----------------------------------------------------------------------------
    def evaluate(self, plan: PlanDocument, mission: Mission, runs: int = 50, seeds: list[int] | None = None,
                 sea: str = "realistic", deadline_s: float | None = None, *, timed: bool = False,
                 padding_s: float = 0.0) -> dict[str, Any]:
        """Monte-Carlo robustness of a plan (no real time): see `robustness.evaluate`."""
        rep = robustness.evaluate(plan, mission, runs=runs, seeds=seeds, sea=sea, deadline_s=deadline_s,
                                  timed=timed, padding_s=padding_s)
        rep["learnt_factors"] = robustness.duration_factors(self.store)
        return rep

    async def evaluate_plan(self, plan_id: str, runs: int = 50, seeds: list[int] | None = None,
                            sea: str = "realistic", deadline_s: float | None = None, *, timed: bool = False,
                            padding_s: float = 0.0) -> dict[str, Any]:
        plan, mission = self.load_plan(plan_id)
        if plan.status != "solved":
            raise ConflictError(f"plan {plan_id} is {plan.status}: only a solved plan can be evaluated")
        return await asyncio.to_thread(self.evaluate, plan, mission, runs, seeds, sea, deadline_s,
                                       timed=timed, padding_s=padding_s)

    def records(self, execution_id: str) -> list[StepRecord]:
        run = self.runs.get(execution_id)
        if run is not None:
            return list(run.sim.records.values())
        rec = self.store.get_execution(execution_id)
        if rec is None:
            raise KeyError(execution_id)
        return [StepRecord.from_dict(r) for r in rec.state.get("records") or []]
