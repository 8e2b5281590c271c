"""Executions of plans by the simulated fleet, replanning, robustness, and IMC export."""

from __future__ import annotations

import asyncio
from typing import Any, Literal

from fastapi import APIRouter, HTTPException, Query, WebSocket, status
from fastapi.responses import JSONResponse, Response
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ...execution import imc_export
from ...execution.manager import DEFAULT_ALERT_DELAY_S, MAX_TIME_SCALE, ConflictError, ExecutionManager
from ...models.mission import Mission, Task
from ...models.plan import PlanDocument
from ..deps import Operator, State, StoreDep, websocket_allowed
from ..solver_pool import Busy
from ..ws_stream import stream_topic
from .plans import engine_or_422

router = APIRouter(tags=["executions"])

Sea = Literal["calm", "realistic", "rough"]


# -- bodies and answers -----------------------------------------------------------------------------
class ExecutionRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    time_scale: float = Field(60.0, gt=0, le=MAX_TIME_SCALE, description="Simulated seconds per real second")
    seed: int = Field(1, ge=0, le=2**31 - 1, description="The sea's and the vehicles' random seed")
    sea: Sea = Field("realistic", description="Sea state: currents, GPS fix times, turns")
    alert_delay_s: float = Field(DEFAULT_ALERT_DELAY_S, gt=0, le=7 * 86400,
                                 description="Send an `alert` when a vehicle's predicted delay passes this, s")
    timed: bool = Field(False, description="Padded, timed plan: ScheduledGoto arrivals (paper's conservative plans)")
    padding_s: float = Field(0.0, ge=0, le=3600, description="Slack per action for a timed plan, s")


class ReplanRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    engine: str = Field("auto", min_length=1, max_length=64, description="`auto` or a name from GET /api/engines")
    time_limit_s: float = Field(10.0, gt=0, le=300, description="The engine's time limit, s")
    tasks: list[Task] | None = Field(None, max_length=1000,
                                     description="When given, replaces the remaining tasks (new contacts)")


class VehicleState(BaseModel):
    model_config = ConfigDict(extra="allow")
    position: list[float] = Field(description="[lon, lat]")
    depth_m: float
    battery_wh: float
    action: str | None = Field(None, description="move | survey | sample | communicate | wait; null when idle")
    task: str | None = None
    heading_deg: float | None = None


class DiscrepancyRow(BaseModel):
    vehicle: str
    action: str
    count: int
    mean_s: float = Field(description="Mean of actual minus planned duration, s")
    std_s: float = Field(description="Standard deviation of actual minus planned duration, s")


class ExecutionView(BaseModel):
    model_config = ConfigDict(extra="allow")
    id: str
    plan_id: str
    status: Literal["running", "done", "aborted", "interrupted"]
    sim_time_s: float
    vehicles: dict[str, VehicleState]
    discrepancy: list[DiscrepancyRow]


class ExecutionSummary(BaseModel):
    model_config = ConfigDict(extra="allow")
    id: str
    plan_id: str
    status: str
    sim_time_s: float | None = None
    created_at: str
    updated_at: str


class Evaluation(BaseModel):
    model_config = ConfigDict(extra="allow")
    plan_id: str
    runs: int
    sea: str
    planned_makespan_s: float
    p50_makespan_s: float
    p90_makespan_s: float
    deadline_s: float
    p_all_delivered: float
    p_all_delivered_before_deadline: float


# -- helpers ------------------------------------------------------------------------------------
def _manager(state: Any) -> ExecutionManager:
    mgr = state.executions
    if mgr is None:
        raise HTTPException(503, detail="executions are not available on this server")
    return mgr


def _msg(e: BaseException) -> str:
    return str(e.args[0]) if isinstance(e, KeyError) and e.args else str(e)


def _plan_and_mission(store: Any, plan_id: str) -> tuple[PlanDocument, Mission]:
    doc = store.get_plan(plan_id)
    if doc is None:
        raise HTTPException(404, detail=f"no plan {plan_id!r}")
    if doc.get("status") != "solved":
        raise HTTPException(409, detail=f"plan {plan_id} is {doc.get('status')}, not solved")
    plan = PlanDocument.model_validate(doc)
    rec = store.get_mission(plan.mission_id)
    if rec is None:
        raise HTTPException(404, detail=f"the mission {plan.mission_id!r} of plan {plan_id!r} is gone")
    return plan, Mission.model_validate(rec.doc)


def _validation_422(e: ValidationError, prefix: str) -> HTTPException:
    return HTTPException(422, detail=[{"loc": ["body", prefix, *[str(x) for x in err.get("loc", ())]],
                                       "msg": err.get("msg", ""), "type": err.get("type", "value_error")}
                                      for err in e.errors()])


# -- routes -------------------------------------------------------------------------------------
@router.post("/api/plans/{plan_id}/executions", status_code=status.HTTP_201_CREATED, response_model=ExecutionView,
             dependencies=[Operator],
             responses={401: {"description": "no or wrong operator token"}, 404: {"description": "no such plan"},
                        409: {"description": "the plan is not solved, or too many executions run"}})
async def start_execution(plan_id: str, state: State, body: ExecutionRequest | None = None) -> dict[str, Any]:
    """The simulated fleet starts executing the plan, `time_scale` simulated seconds per real second."""
    body = body or ExecutionRequest()
    mgr = _manager(state)
    try:
        return await mgr.start(plan_id, body.time_scale, body.seed, body.sea, alert_delay_s=body.alert_delay_s,
                               timed=body.timed, padding_s=body.padding_s)
    except KeyError as e:
        raise HTTPException(404, detail=_msg(e)) from None
    except ConflictError as e:
        raise HTTPException(409, detail=str(e)) from None
    except ValueError as e:
        raise HTTPException(422, detail=[{"loc": ["body"], "msg": str(e), "type": "value_error"}]) from None


@router.get("/api/executions", response_model=list[ExecutionSummary])
async def list_executions(state: State, status_: str | None = Query(None, alias="status",
                                                                      pattern="^(running|done|aborted|interrupted)$")
                          ) -> list[dict[str, Any]]:
    return _manager(state).list(status_)


@router.get("/api/executions/{execution_id}", response_model=ExecutionView,
            responses={404: {"description": "no such execution"}})
async def get_execution(execution_id: str, state: State,
                        steps: bool = Query(False, description="Include every step's planned and actual times")
                        ) -> dict[str, Any]:
    try:
        return _manager(state).get(execution_id, steps=steps)
    except KeyError as e:
        raise HTTPException(404, detail=_msg(e)) from None


@router.get("/api/executions/{execution_id}/events", responses={404: {"description": "no such execution"}})
async def execution_events(execution_id: str, state: State, after: int = Query(0, ge=0),
                           limit: int = Query(10000, ge=1, le=100000)) -> list[dict[str, Any]]:
    """Every event, alert and end so far, in order, each with its `seq` (pass `after` to page)."""
    try:
        return _manager(state).events(execution_id, after=after, limit=limit)
    except KeyError as e:
        raise HTTPException(404, detail=_msg(e)) from None


@router.post("/api/executions/{execution_id}/abort", response_model=ExecutionView, dependencies=[Operator],
             responses={401: {"description": "no or wrong operator token"},
                        404: {"description": "no such execution"}, 409: {"description": "not running"}})
async def abort_execution(execution_id: str, state: State) -> dict[str, Any]:
    """Stop it; the fleet holds its last state."""
    try:
        return await _manager(state).abort(execution_id)
    except KeyError as e:
        raise HTTPException(404, detail=_msg(e)) from None
    except ConflictError as e:
        raise HTTPException(409, detail=str(e)) from None


@router.post("/api/executions/{execution_id}/replan", status_code=status.HTTP_201_CREATED,
             response_model=PlanDocument, response_model_by_alias=True, dependencies=[Operator],
             responses={401: {"description": "no or wrong operator token"},
                        404: {"description": "no such execution"},
                        409: {"description": "no longer simulated, or already replanning"},
                        503: {"description": "planner busy; see Retry-After"}})
async def replan_execution(execution_id: str, state: State, body: ReplanRequest | None = None
                           ) -> PlanDocument | JSONResponse:
    """Plan again from the fleet's state now; the execution switches to the new plan when solved.
    The answer is the new plan document; its `mission_id` is a new mission holding that state."""
    body = body or ReplanRequest()
    mgr = _manager(state)
    if not mgr.exists(execution_id):
        raise HTTPException(404, detail=f"no execution {execution_id!r}")
    engine = await asyncio.to_thread(engine_or_422, body.engine)
    try:
        out = await mgr.replan(execution_id, engine=engine, time_limit_s=body.time_limit_s, tasks=body.tasks)
    except Busy as e:
        return JSONResponse({"detail": str(e)}, status_code=503, headers={"Retry-After": str(e.retry_after_s)})
    except KeyError as e:
        raise HTTPException(404, detail=_msg(e)) from None
    except ConflictError as e:
        raise HTTPException(409, detail=str(e)) from None
    except ValidationError as e:
        raise _validation_422(e, "mission") from None
    except ValueError as e:
        raise HTTPException(422, detail=[{"loc": ["body", "tasks"], "msg": str(e), "type": "value_error"}]) from None
    return out.plan


@router.get("/api/plans/{plan_id}/vehicles/{vehicle}/imc", response_class=Response,
            responses={200: {"content": {"application/octet-stream": {}},
                             "description": "one serialized IMC PlanSpecification"},
                       404: {"description": "no such plan or vehicle"}, 409: {"description": "plan not solved"}})
async def vehicle_imc(plan_id: str, vehicle: str, store: StoreDep,
                      timed: bool = Query(False, description="ScheduledGoto arrivals on the padded schedule"),
                      padding_s: float = Query(0.0, ge=0, le=3600, description="Slack per action when timed, s"),
                      dispatch_at: float | None = Query(None, ge=0, le=4_102_444_800,
                                                        description="Unix time of dispatch (default now)")
                      ) -> Response:
    """That vehicle's part of the plan as one serialized IMC PlanSpecification (binary, as DUNE reads it)."""
    plan, mission = _plan_and_mission(store, plan_id)
    if vehicle not in {v.id for v in mission.vehicles}:
        raise HTTPException(404, detail=f"no vehicle {vehicle!r} in the plan's mission")
    data = await asyncio.to_thread(imc_export.export_vehicle_plan, plan, mission, vehicle, timed=timed,
                                   padding_s=padding_s, dispatch_at=dispatch_at)
    name = imc_export.plan_id_for(plan, vehicle)
    return Response(content=data, media_type="application/octet-stream",
                    headers={"Content-Disposition": f'attachment; filename="{name}.imc"'})


@router.get("/api/plans/{plan_id}/evaluate", response_model=Evaluation,
            responses={404: {"description": "no such plan"}, 409: {"description": "plan not solved"}})
async def evaluate_plan(plan_id: str, state: State,
                        runs: int = Query(50, ge=1, le=500, description="Simulated runs (seeds seed..seed+runs-1)"),
                        sea: Sea = Query("realistic"),
                        seed: int = Query(1, ge=0, le=2**31 - 1, description="First seed"),
                        deadline_s: float | None = Query(None, gt=0, le=30 * 86400,
                                                         description="Default: 1.1 x the planned makespan"),
                        timed: bool = Query(False), padding_s: float = Query(0.0, ge=0, le=3600)
                        ) -> dict[str, Any]:
    """Robustness: Monte-Carlo of the plan in the simulated sea, as fast as possible."""
    plan, mission = _plan_and_mission(state.store, plan_id)
    mgr = _manager(state)
    seeds = list(range(seed, seed + runs))
    return await asyncio.to_thread(mgr.evaluate, plan, mission, runs, seeds, sea, deadline_s,
                                   timed=timed, padding_s=padding_s)


@router.websocket("/ws/executions/{execution_id}")
async def execution_ws(ws: WebSocket, execution_id: str) -> None:
    """`state` first, then every `state`, `event`, `alert` of the execution, and `done` at its end."""
    state = ws.app.state.pierside
    if not websocket_allowed(ws):
        await ws.close(code=4401)
        return
    mgr = state.executions
    await ws.accept()
    if mgr is None or not mgr.exists(execution_id):
        await ws.close(code=4404, reason="no such execution")
        return

    def first() -> list[dict[str, Any]]:
        view = mgr.get(execution_id)
        snap = {"type": "state", "execution_id": execution_id, "status": view["status"],
                "sim_time_s": view["sim_time_s"], "vehicles": view["vehicles"], "progress": view.get("progress"),
                "plan_id": view["plan_id"], "predicted_delay_s": view.get("predicted_delay_s")}
        if view["status"] == "running":
            return [snap]
        return [snap, {"type": "done", "execution_id": execution_id, "status": view["status"],
                       "sim_time_s": view["sim_time_s"], "discrepancy": view["discrepancy"],
                       "delivered_tasks": view.get("delivered_tasks"), "message": view.get("message")}]

    await stream_topic(ws, state.bus, f"execution:{execution_id}", first=first,
                       last=lambda m: m.get("type") == "done")
