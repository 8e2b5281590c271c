"""Executions of plans by the simulated fleet, replanning, robustness, and IMC export."""

from __future__ import annotations

import asyncio
import json
from collections.abc import Awaitable, Callable
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, HTTPException, Path, Query, Request, WebSocket, status
from fastapi.responses import JSONResponse, Response
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from ...execution import imc_export
from ...execution.fleet import BindingError, DispatchError, FleetOptions
from ...execution.fleets import MAX_TIME_SCALE
from ...execution.manager import (
    DEFAULT_ALERT_DELAY_S,
    MIN_ALERT_DELAY_S,
    ConflictError,
    ExecutionManager,
    UnknownVehicle,
    topic,
)
from ...execution.preflight import PreflightError
from ...models.execution import (
    ExecutionMessage,
    ExecutionStatus,
    ExecutionSummary,
    ExecutionView,
    FleetName,
    PreflightReport,
    Proposal,
)
from ...models.mission import Identifier, Mission, Task
from ...models.plan import PlanDocument
from ...store.sql import MAX_SEQ
from ..deps import AppState, Operator, State, StoreDep
from ..solver_pool import Busy
from ..ws_stream import stream_topic
from .plans import engine_or_422

router = APIRouter(tags=["executions"])

Sea = Literal["calm", "realistic", "rough"]


# -- bodies --------------------------------------------------------------------------------------
MAX_TASKS = 1000  # as many as a mission holds
SystemName = Annotated[str, Field(min_length=1, max_length=64, description="An IMC system name (GET /api/systems)")]


class ExecutionRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    fleet: FleetName = Field("sim", description="`sim`: the simulated fleet; `imc`: real vehicles over IMC")
    vehicles: dict[Identifier, SystemName] = Field(
        default_factory=dict, max_length=64,
        description="fleet imc: each plan vehicle -> the IMC system it is sent to (every plan vehicle with steps)")
    time_scale: float = Field(60.0, gt=0, le=MAX_TIME_SCALE,
                              description=("sim: simulated seconds per real second. Ignored for fleet imc: an "
                                           "execution on real vehicles is timed by the vehicles' own clocks (the "
                                           "timestamps of their IMC messages), whatever their rate"))
    seed: int = Field(1, ge=0, le=2**31 - 1, description="The sea's and the vehicles' random seed")
    sea: Sea = Field("realistic", description="Sea state: currents, GPS fix times, turns")
    alert_delay_s: float = Field(DEFAULT_ALERT_DELAY_S, ge=MIN_ALERT_DELAY_S, le=7 * 86400,
                                 description="Send an `alert` when a vehicle's predicted delay passes this, s")
    timed: bool = Field(False, description="Padded, timed plan: ScheduledGoto arrivals (paper's conservative plans)")
    padding_s: float = Field(0.0, ge=0, le=3600, description="Slack per action for a timed plan, s")
    confirm_warnings: bool = Field(False, description=(
        "fleet imc: the operator confirms the pre-flight warnings (POST /api/plans/{id}/preflight); without it "
        "a dispatch with warnings is refused with 409. Needs `confirmed_by`; recorded in the execution's events"))
    confirmed_by: str | None = Field(None, min_length=1, max_length=100,
                                     description="fleet imc: who confirmed the pre-flight warnings")


class AbortRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    vehicles: list[Identifier] | None = Field(
        None, min_length=1, max_length=64, description="Stop these plan vehicles only (default: all, ending it)")


class EmergencyAbortRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    vehicles: list[Identifier] | None = Field(
        None, min_length=1, max_length=64,
        description="Abort these plan vehicles only (default: all, ending the execution)")


class ReplanPreviewRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    engine: str = Field("auto", min_length=1, max_length=64, description="`auto` or a name from GET /api/engines")
    time_limit_s: float = Field(10.0, gt=0, le=300, description="The engine's time limit, s")
    tasks: list[Task] | None = Field(
        None, max_length=MAX_TASKS,
        description=("When given, replaces the remaining tasks (new contacts). Together with the data held on "
                     "board they make the new mission: its rules apply (unique ids, payloads some vehicle "
                     "carries); a mission they break is refused with 422 naming `tasks`. A task whose data was "
                     "delivered or is on board is not collected again (held data is handed over by its holder)"))
    vehicles: list[Identifier] | None = Field(
        None, min_length=1, max_length=64,
        description=("The vehicles that take work. Default: every vehicle the operator did not stop, abort or "
                     "send home and whose part neither failed nor ran out of battery. Naming a stopped one "
                     "gives it work again. The others keep what they do; data they hold is left out (bring "
                     "them home to deliver it)"))


class ReplanRequest(ReplanPreviewRequest):
    switch: bool = Field(True, description=(
        "false: plan and keep it as the execution's proposal, not switched to (the answer is the plan; "
        "the proposal, with what each vehicle gets, is in GET /api/executions/{id}); confirm it with "
        "POST /api/executions/{id}/switch"))


class ReplanPreview(BaseModel):
    """A replan planned and not switched to: the plan, and the proposal naming what each vehicle gets
    (null when no plan was found: see the plan's status and diagnosis)."""

    plan: PlanDocument
    proposal: Proposal | None = None


class SwitchRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    plan_id: str = Field(min_length=1, max_length=64, description="The execution's latest proposal's plan_id")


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
ExecutionId = Annotated[str, Path(min_length=1, max_length=64)]
PlanId = Annotated[str, Path(min_length=1, max_length=64)]
def _manager(request: Request) -> ExecutionManager:
    return request.app.state.pierside.executions


_MGR = Annotated[ExecutionManager, Depends(_manager)]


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


def _tasks_422(e: ValidationError) -> HTTPException:
    """The new mission broke a rule: only `tasks` came from the caller, so the error names it."""
    detail = []
    for err in e.errors():
        loc = [str(x) for x in err.get("loc", ())]
        detail.append({"loc": ["body", "tasks", *(loc[1:] if loc[:1] == ["tasks"] else loc)],
                       "msg": err.get("msg", ""), "type": err.get("type", "value_error")})
    return HTTPException(422, detail=detail)


def _body_422(field: str, msg: str, *more: str | int) -> HTTPException:
    return HTTPException(422, detail=[{"loc": ["body", field, *more], "msg": msg, "type": "value_error"}])


# the execution routes that take what POST /api/plans/{plan_id}/executions answers (for stateful clients)
_EXECUTION_LINKS = {
    name: {"operationRef": f"#/paths/{path.replace('/', '~1')}/{method}",
           "parameters": {"execution_id": "$response.body#/id"}}
    for name, path, method in (
        ("GetExecution", "/api/executions/{execution_id}", "get"),
        ("GetExecutionEvents", "/api/executions/{execution_id}/events", "get"),
        ("AbortExecution", "/api/executions/{execution_id}/abort", "post"),
        ("EmergencyAbortExecution", "/api/executions/{execution_id}/emergency-abort", "post"),
        ("ReplanExecution", "/api/executions/{execution_id}/replan", "post"),
        ("PreviewReplan", "/api/executions/{execution_id}/replan/preview", "post"),
    )
}


# -- routes -------------------------------------------------------------------------------------
@router.post("/api/plans/{plan_id}/executions", status_code=status.HTTP_201_CREATED, response_model=ExecutionView,
             dependencies=[Operator],
             responses={201: {"description": "the execution, running", "links": _EXECUTION_LINKS},
                        401: {"description": "no or wrong operator token"}, 404: {"description": "no such plan"},
                        409: {"description": ("the plan is not solved, too many executions run, a bound system is "
                                              "not heard or runs another plan, a vehicle refused the plan "
                                              "(its own words in `detail`; send again), or fleet imc: the "
                                              "pre-flight check failed (`detail` names the vehicle and the item) "
                                              "or has warnings not confirmed (`confirm_warnings`, `confirmed_by`)")},
                        422: {"description": "invalid body; a plan vehicle left unbound is named in `loc`"}})
async def start_execution(plan_id: PlanId, mgr: _MGR, body: ExecutionRequest | None = None) -> ExecutionView:
    """The fleet starts executing the plan: the simulated one, `time_scale` simulated seconds per real
    second, or real vehicles over IMC (`fleet: imc`, each plan vehicle bound to a system in `vehicles`),
    after their pre-flight check (a fail refuses it; warnings need `confirm_warnings` and
    `confirmed_by`), timed by the vehicles' own clocks (`time_scale` is ignored)."""
    body = body or ExecutionRequest()
    options = _options(body, mgr)
    try:
        return await mgr.start(plan_id, options, alert_delay_s=body.alert_delay_s)
    except KeyError as e:
        raise HTTPException(404, detail=_msg(e)) from None
    except (ConflictError, PreflightError) as e:
        raise HTTPException(409, detail=str(e)) from None
    except BindingError as e:
        if e.conflict:
            raise HTTPException(409, detail=str(e)) from None
        raise _body_422("vehicles", str(e), e.vehicle) from None
    except DispatchError as e:
        raise HTTPException(409, detail=str(e)) from None
    except ValueError as e:
        raise HTTPException(422, detail=[{"loc": ["body"], "msg": str(e), "type": "value_error"}]) from None


def _options(body: ExecutionRequest, mgr: ExecutionManager) -> FleetOptions:
    if body.fleet not in mgr.fleets.kinds():
        raise _body_422("fleet", f"fleet {body.fleet!r} is not available on this server (no IMC link configured)")
    if body.confirm_warnings and not body.confirmed_by:
        raise _body_422("confirmed_by", "confirm_warnings needs the name of who confirms them")
    return FleetOptions(kind=body.fleet, time_scale=body.time_scale, seed=body.seed, sea=body.sea,
                        timed=body.timed, padding_s=body.padding_s, bindings=dict(body.vehicles),
                        confirm_warnings=body.confirm_warnings, confirmed_by=body.confirmed_by)


@router.post("/api/plans/{plan_id}/preflight", response_model=PreflightReport, dependencies=[Operator],
             responses={401: {"description": "no or wrong operator token (it asks the vehicles for their entities)"},
                        404: {"description": "no such plan"}, 409: {"description": "plan not solved"},
                        422: {"description": ("invalid body; not fleet imc, or no IMC link; a plan vehicle left "
                                              "unbound is named in `loc`")}})
async def preflight_plan(plan_id: PlanId, mgr: _MGR, body: ExecutionRequest) -> PreflightReport:
    """The pre-flight checklist of dispatching the plan to real vehicles with these bindings (the body
    of the dispatch itself): per bound vehicle, from the plan and its own IMC messages, whether it is
    heard, in SERVICE, running no plan, with a valid GPS fix, fuel for its part and a reserve, the
    payload entities its part switches, near its part's start, its clock near ours; each item pass,
    warn, fail or not_reported, with its figure. Nothing is sent to a vehicle but an EntityList
    query; nothing is stored."""
    if body.fleet != "imc":
        raise _body_422("fleet", "a pre-flight check is for real vehicles: fleet imc")
    options = _options(body, mgr)
    try:
        return await mgr.preflight(plan_id, options)
    except KeyError as e:
        raise HTTPException(404, detail=_msg(e)) from None
    except ConflictError as e:
        raise HTTPException(409, detail=str(e)) from None
    except BindingError as e:
        raise _body_422("vehicles", str(e), e.vehicle) from None
    except ValueError as e:
        raise HTTPException(422, detail=[{"loc": ["body"], "msg": str(e), "type": "value_error"}]) from None


# long answers are serialised in a thread: the event loop runs the executions meanwhile
_SUMMARIES = TypeAdapter(list[ExecutionSummary])


async def _json(dump: Callable[[Any], bytes | str], items: Any) -> Response:
    return Response(await asyncio.to_thread(dump, items), media_type="application/json")


@router.get("/api/executions", response_model=list[ExecutionSummary])
async def list_executions(mgr: _MGR, status_: ExecutionStatus | None = Query(None, alias="status"),
                          limit: int = Query(1000, ge=1, le=10000), offset: int = Query(0, ge=0, le=MAX_SEQ)
                          ) -> Response:
    """Executions, newest first (`limit` and `offset` page them)."""
    return await _json(_SUMMARIES.dump_json, await mgr.list(status_, limit, offset))


@router.get("/api/executions/{execution_id}", response_model=ExecutionView,
            responses={404: {"description": "no such execution"}})
async def get_execution(execution_id: ExecutionId, mgr: _MGR,
                        steps: bool = Query(False, description="Include every step's record")) -> ExecutionView:
    try:
        return await mgr.get(execution_id, steps=steps)
    except KeyError as e:
        raise HTTPException(404, detail=_msg(e)) from None


@router.get("/api/executions/{execution_id}/events", response_model=list[ExecutionMessage],
            responses={404: {"description": "no such execution"}})
async def execution_events(execution_id: ExecutionId, mgr: _MGR, after: int = Query(0, ge=0, le=MAX_SEQ),
                           limit: int = Query(10000, ge=1, le=100000)) -> Response:
    """Every stored message (events, alerts, proposals, vehicle notices, the end), in order, each with
    its `seq` (pass `after` to page)."""
    try:
        # stored messages were checked against ExecutionMessage as they were read (models.execution.parse_message)
        return await _json(json.dumps, await mgr.events(execution_id, after=after, limit=limit))
    except KeyError as e:
        raise HTTPException(404, detail=_msg(e)) from None


@router.post("/api/executions/{execution_id}/abort", response_model=ExecutionView, dependencies=[Operator],
             responses={401: {"description": "no or wrong operator token"},
                        404: {"description": "no such execution"}, 409: {"description": "not running"},
                        422: {"description": "a vehicle the execution does not have"}})
async def abort_execution(execution_id: ExecutionId, mgr: _MGR, body: AbortRequest | None = None) -> ExecutionView:
    """Stop it (or only `vehicles`): each vehicle's plan ends where it is (real vehicles: PlanControl
    STOP), recorded as a `stopped` event. The emergency (IMC Abort: stop and surface) is
    `POST /api/executions/{id}/emergency-abort`."""
    return await _stopping(mgr.abort(execution_id, body.vehicles if body else None))


@router.post("/api/executions/{execution_id}/emergency-abort", response_model=ExecutionView, dependencies=[Operator],
             responses={401: {"description": "no or wrong operator token"},
                        404: {"description": "no such execution"},
                        409: {"description": "no longer followed by this server"},
                        422: {"description": "a vehicle the execution does not have"}})
async def emergency_abort_execution(execution_id: ExecutionId, mgr: _MGR,
                                    body: EmergencyAbortRequest | None = None) -> ExecutionView:
    """The emergency, not a stop: every vehicle (or only `vehicles`) is sent IMC `Abort`, whatever its
    part is doing: DUNE stops at once and surfaces. Each is recorded as an `emergency_abort` event with
    what the vehicle said; all of them ends the execution `aborted`. A stop (PlanControl STOP, the
    vehicle ends its plan where it is) is `POST /api/executions/{id}/abort`."""
    return await _stopping(mgr.emergency_abort(execution_id, body.vehicles if body else None))


async def _stopping(call: Awaitable[ExecutionView]) -> ExecutionView:
    """A stop or an emergency abort, its errors as the routes answer them (one mapping for both)."""
    try:
        return await call
    except KeyError as e:
        raise HTTPException(404, detail=_msg(e)) from None
    except ConflictError as e:
        raise HTTPException(409, detail=str(e)) from None
    except UnknownVehicle as e:
        raise _body_422("vehicles", str(e), e.index) from None


_REPLAN_RESPONSES: dict[int | str, dict[str, Any]] = {
    401: {"description": "no or wrong operator token"},
    404: {"description": "no such execution"},
    409: {"description": "no longer followed, already replanning, or a vehicle refused the new plan"},
    422: {"description": "invalid body, `tasks` that make an invalid mission, or a vehicle it does not have"},
    503: {"description": "planner busy; see Retry-After"}}


async def _replanning(mgr: ExecutionManager, execution_id: str, body: ReplanPreviewRequest,
                      switch: bool) -> tuple[PlanDocument, dict[str, Any] | None] | JSONResponse:
    if not await mgr.exists(execution_id):
        raise HTTPException(404, detail=f"no execution {execution_id!r}")
    engine = await asyncio.to_thread(engine_or_422, body.engine)
    try:
        out, proposal = await mgr.replan_preview(execution_id, engine=engine, time_limit_s=body.time_limit_s,
                                                 tasks=body.tasks, vehicles=body.vehicles, switch=switch)
    except Busy as e:
        return JSONResponse({"detail": str(e)}, status_code=503, headers={"Retry-After": str(e.retry_after_s)})
    except KeyError as e:
        raise HTTPException(404, detail=_msg(e)) from None
    except ConflictError as e:
        raise HTTPException(409, detail=str(e)) from None
    except UnknownVehicle as e:
        raise _body_422("vehicles", str(e), e.index) from None
    except ValidationError as e:
        raise _tasks_422(e) from None
    except DispatchError as e:
        raise HTTPException(409, detail=str(e)) from None
    return out.plan, proposal


@router.post("/api/executions/{execution_id}/replan", status_code=status.HTTP_201_CREATED,
             response_model=PlanDocument, response_model_by_alias=True, dependencies=[Operator],
             responses=_REPLAN_RESPONSES)
async def replan_execution(execution_id: ExecutionId, mgr: _MGR, body: ReplanRequest | None = None
                           ) -> PlanDocument | JSONResponse:
    """Plan again from the fleet's state now; the execution switches to the new plan when solved (real
    vehicles are sent it), for the vehicles that take work (`vehicles`; by default not the ones the
    operator stopped nor those whose part failed); the others keep what they do. Data delivered or on
    board is not collected again. The answer is the new plan document; its `mission_id` is a new
    mission holding that state. With `switch: false` it is only the execution's proposal:
    `POST .../switch` confirms it (`POST .../replan/preview` answers what each vehicle gets)."""
    body = body or ReplanRequest()
    got = await _replanning(mgr, execution_id, body, body.switch)
    return got if isinstance(got, JSONResponse) else got[0]


@router.post("/api/executions/{execution_id}/replan/preview", status_code=status.HTTP_201_CREATED,
             response_model=ReplanPreview, response_model_by_alias=True, dependencies=[Operator],
             responses=_REPLAN_RESPONSES)
async def preview_replan(execution_id: ExecutionId, mgr: _MGR, body: ReplanPreviewRequest | None = None
                         ) -> ReplanPreview | JSONResponse:
    """A replan to confirm: planned as `POST .../replan` would, kept as the execution's proposal and not
    switched to. The answer names who takes work and, per vehicle, the tasks it gets and the data it
    carries home, and the data left on board vehicles that take no work. The simulated fleet waits for
    the confirmation (at most two minutes); real vehicles go on meanwhile. Confirm with
    `POST /api/executions/{id}/switch {plan_id}`."""
    got = await _replanning(mgr, execution_id, body or ReplanPreviewRequest(), False)
    if isinstance(got, JSONResponse):
        return got
    plan, proposal = got
    return ReplanPreview(plan=plan, proposal=Proposal.model_validate(proposal) if proposal is not None else None)


def _conflicts(e: BaseException) -> HTTPException:
    if isinstance(e, KeyError):
        return HTTPException(404, detail=_msg(e))
    return HTTPException(409, detail=str(e))


@router.post("/api/executions/{execution_id}/switch", response_model=ExecutionView, dependencies=[Operator],
             responses={401: {"description": "no or wrong operator token"},
                        404: {"description": "no such execution"},
                        409: {"description": ("not its latest proposal, or the fleet moved on since it was "
                                              "planned (preview again), or a vehicle refused it")}})
async def switch_execution(execution_id: ExecutionId, mgr: _MGR, body: SwitchRequest) -> ExecutionView:
    """Switch to the execution's latest proposal (a preview, or one made at an alert) for the vehicles it
    names, once it is checked to be still what the fleet is: no data delivered or gathered since it was
    planned, no vehicle stopped or failed since."""
    try:
        return await mgr.adopt(execution_id, body.plan_id)
    except (KeyError, ConflictError, DispatchError) as e:
        raise _conflicts(e) from None


@router.delete("/api/executions/{execution_id}/proposal", response_model=ExecutionView, dependencies=[Operator],
               responses={401: {"description": "no or wrong operator token"},
                          404: {"description": "no such execution"}, 409: {"description": "no longer followed"}})
async def dismiss_proposal(execution_id: ExecutionId, mgr: _MGR) -> ExecutionView:
    """Drop the execution's proposal (a preview not confirmed: the simulated fleet goes on)."""
    try:
        return await mgr.dismiss(execution_id)
    except (KeyError, ConflictError) as e:
        raise _conflicts(e) from None


@router.post("/api/executions/{execution_id}/vehicles/{vehicle}/home", response_model=ExecutionView,
             dependencies=[Operator],
             responses={401: {"description": "no or wrong operator token"},
                        404: {"description": "no such execution, or no such vehicle in it"},
                        409: {"description": ("no longer followed; the vehicle runs its part (stop it first) or "
                                              "its way home already; its battery is empty; the way home breaks the "
                                              "mission's rules (in the checker's words); the vehicle refused it")}})
async def bring_home(execution_id: ExecutionId, vehicle: Annotated[str, Path(min_length=1, max_length=64)],
                     mgr: _MGR) -> ExecutionView:
    """Bring a stopped or failed vehicle home: its own plan from where it is to its depot, round the
    chart's keep-out areas, delivering there the data it holds; the other vehicles go on with their parts
    and the execution follows it to the end of that plan (a `home` event says it was sent)."""
    try:
        return await mgr.bring_home(execution_id, vehicle)
    except (KeyError, ConflictError, DispatchError) as e:
        raise _conflicts(e) from None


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
    plan, mission = await asyncio.to_thread(_plan_and_mission, store, plan_id)
    if vehicle not in {v.id for v in mission.vehicles}:
        raise HTTPException(404, detail=f"no vehicle {vehicle!r} in the plan's mission")
    data = await asyncio.to_thread(imc_export.export_vehicle_plan, plan, mission, vehicle, timed=timed,
                                   padding_s=padding_s, dispatch_at=dispatch_at)
    name = imc_export.plan_id_for(plan, vehicle)
    return Response(content=data, media_type="application/octet-stream",
                    headers={"Content-Disposition": f'attachment; filename="{name}.imc"'})


@router.get("/api/plans/{plan_id}/evaluate", response_model=Evaluation,
            responses={404: {"description": "no such plan"}, 409: {"description": "plan not solved"}})
async def evaluate_plan(plan_id: PlanId, state: State, mgr: _MGR,
                        runs: int = Query(50, ge=1, le=500, description="Simulated runs (seeds seed..seed+runs-1)"),
                        sea: Sea = Query("realistic"),
                        seed: int = Query(1, ge=0, le=2**31 - 1, description="First seed"),
                        deadline_s: float | None = Query(None, gt=0, le=30 * 86400,
                                                         description="Default: 1.1 x the planned makespan"),
                        timed: bool = Query(False), padding_s: float = Query(0.0, ge=0, le=3600)
                        ) -> dict[str, Any]:
    """Robustness: Monte-Carlo of the plan in the simulated sea, as fast as possible."""
    plan, mission = await asyncio.to_thread(_plan_and_mission, state.store, plan_id)
    seeds = list(range(seed, seed + runs))
    return await asyncio.to_thread(mgr.evaluate, plan, mission, runs, seeds, sea, deadline_s,
                                   timed=timed, padding_s=padding_s)


@router.websocket("/ws/executions/{execution_id}")
async def execution_ws(ws: WebSocket, execution_id: str) -> None:
    """`state` first, then every message of the execution (`models.execution.ExecutionMessage`), and
    `done` at its end; an execution that is over sends `state` and the `done` it ended with."""
    state: AppState = ws.app.state.pierside
    mgr = state.executions
    await ws.accept()
    if not await mgr.exists(execution_id):
        await ws.close(code=4404, reason="no such execution")
        return
    await stream_topic(ws, state.bus, topic(execution_id), first=lambda: mgr.opening(execution_id),
                       last=lambda m: m["type"] == "done", once_per_seq=True)
