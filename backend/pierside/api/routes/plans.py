"""Planning a stored mission, and reading plans and their PDDL texts."""

from __future__ import annotations

import asyncio
from typing import Literal

from fastapi import APIRouter, HTTPException, WebSocket, status
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field

from ...core.engines import registry
from ...core.pddl_plan import pddl_texts
from ...models.mission import Mission
from ...models.plan import PlanDocument
from ..deps import Operator, State, StoreDep
from ..openapi_refs import PLAN_LINKS, MissionId, PlanId
from ..planning import prefer_robust, progress_topic, run_plan
from ..solver_pool import Busy
from ..ws_stream import stream_topic
from .missions import load_mission

router = APIRouter(tags=["plans"])


class PlanRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    engine: str = Field("auto", min_length=1, max_length=64, description="`auto` or a name from GET /api/engines")
    time_limit_s: float = Field(10.0, gt=0, le=300, description="The engine's time limit, s")
    prefer: Literal["makespan", "p90"] = Field(
        "makespan",
        description=("`p90`: return, among this plan and the mission's earlier solved plans that still obey its "
                     "rules, the one with the best 90th-percentile makespan in the simulated sea"),
    )
    robust_runs: int = Field(30, ge=5, le=200, description="Monte-Carlo runs per candidate when prefer is p90")
    sea: Literal["calm", "realistic", "rough"] = Field("realistic", description="Sea state for prefer p90")


class PlanSummary(BaseModel):
    id: str
    mission_id: str
    status: str
    engine: str
    makespan_s: float | None = None
    lower_bound_s: float | None = None
    solve_time_s: float | None = None
    created_at: str


class PddlTexts(BaseModel):
    domain: str
    problem: str
    plan: str | None = Field(None, description="The plan as checked, in the paper's `t: (ACTION args) [d]` form")
    engine_plan: str | None = Field(None, description="The engine's own output before re-timing (PDDL engines)")


class Solving(BaseModel):
    id: str
    status: str = "solving"


def engine_or_422(name: str) -> str:
    if name == "auto":
        return name
    infos = {e.name: e for e in registry.available()}
    info = infos.get(name)
    if info is None:
        raise HTTPException(422, detail=[{"loc": ["body", "engine"], "type": "value_error",
                                          "msg": f"unknown engine {name!r}; known: auto, {', '.join(infos)}"}])
    if not info.available:
        raise HTTPException(422, detail=[{"loc": ["body", "engine"], "type": "value_error",
                                          "msg": f"engine {name!r} cannot run on this server: {info.detail}"}])
    return name


def busy_response(e: Busy) -> JSONResponse:
    return JSONResponse({"detail": str(e)}, status_code=503, headers={"Retry-After": str(e.retry_after_s)})


@router.post("/api/missions/{mission_id}/plans", status_code=status.HTTP_201_CREATED, response_model=PlanDocument,
             dependencies=[Operator], response_model_by_alias=True,
             responses={201: {"description": "Planned (solved or not: see status)", "links": PLAN_LINKS},
                        401: {"description": "no or wrong operator token"}, 404: {"description": "no such mission"},
                        503: {"description": "planner busy; see Retry-After"}})
async def plan(mission_id: MissionId, state: State, body: PlanRequest | None = None) -> PlanDocument | JSONResponse:
    body = body or PlanRequest()
    _, mission = await asyncio.to_thread(load_mission, state.store, mission_id)
    engine = await asyncio.to_thread(engine_or_422, body.engine)
    try:
        out = await run_plan(state, mission=mission, mission_id=mission_id, engine=engine,
                             time_limit_s=body.time_limit_s)
    except Busy as e:
        return busy_response(e)
    if body.prefer == "p90":
        return await prefer_robust(state, mission=mission, mission_id=mission_id, new=out.plan,
                                   runs=body.robust_runs, sea=body.sea)
    return out.plan


@router.get("/api/missions/{mission_id}/plans", response_model=list[PlanSummary],
            responses={404: {"description": "no such mission"}})
def list_plans(mission_id: MissionId, store: StoreDep) -> list[PlanSummary]:
    load_mission(store, mission_id)
    return [PlanSummary(**p) for p in store.list_plans(mission_id)]


def _plan_or_404(store: StoreDep, plan_id: str) -> dict:
    doc = store.get_plan(plan_id)
    if doc is None:
        raise HTTPException(404, detail=f"no plan {plan_id!r}")
    return doc


@router.get("/api/plans/{plan_id}", response_model=PlanDocument, response_model_by_alias=True,
            responses={202: {"model": Solving, "description": "still being solved"},
                       404: {"description": "no such plan"}})
def get_plan(plan_id: PlanId, store: StoreDep) -> PlanDocument | JSONResponse:
    doc = _plan_or_404(store, plan_id)
    if doc["status"] == "solving":
        return JSONResponse(Solving(id=plan_id).model_dump(), status_code=202)
    return PlanDocument.model_validate(doc)


@router.post("/api/plans/{plan_id}/cancel", status_code=202, dependencies=[Operator],
             responses={401: {"description": "no or wrong operator token"}, 404: {"description": "no such plan"},
                        409: {"description": "not being solved"}})
async def cancel_plan(plan_id: PlanId, state: State) -> dict:
    doc = await asyncio.to_thread(_plan_or_404, state.store, plan_id)
    if doc["status"] != "solving" or not await state.pool.cancel_solve(plan_id):
        raise HTTPException(409, detail=f"plan {plan_id} is not being solved")
    return {"id": plan_id, "cancelling": True}


@router.get("/api/plans/{plan_id}/pddl", response_model=PddlTexts,
            responses={404: {"description": "no such plan"}, 409: {"description": "still being solved"}})
async def get_pddl(plan_id: PlanId, store: StoreDep) -> PddlTexts:
    doc = await asyncio.to_thread(_plan_or_404, store, plan_id)
    if doc["status"] == "solving":
        raise HTTPException(409, detail="the plan is still being solved")
    texts = await asyncio.to_thread(store.get_pddl, plan_id) or {}
    if "domain" not in texts or "problem" not in texts or ("plan" not in texts and doc["status"] == "solved"):
        rec = await asyncio.to_thread(store.get_mission, doc["mission_id"])
        if rec is None:
            raise HTTPException(404, detail="the plan's mission was deleted")
        plan_doc = PlanDocument.model_validate(doc)
        made = await asyncio.to_thread(pddl_texts, Mission.model_validate(rec.doc), plan_doc)
        texts = {**made, **texts}
        await asyncio.to_thread(store.save_plan, doc, texts)
    return PddlTexts(**texts)


@router.websocket("/ws/missions/{mission_id}/progress")
async def progress(ws: WebSocket, mission_id: str) -> None:
    """Anytime progress of the solves of a mission (`models.execution.PlanningMessage`): `started`,
    `progress` per improvement, `done`. (The router's reader guard lets only readers in.)"""
    state = ws.app.state.pierside
    await ws.accept()
    await stream_topic(ws, state.bus, progress_topic(mission_id))
