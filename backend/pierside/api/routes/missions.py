"""Missions: store, list, read, replace, delete."""

from __future__ import annotations

import uuid

from fastapi import APIRouter, HTTPException, Query, Response, status
from pydantic import BaseModel

from ...models.mission import Mission
from ...store import MissionRecord, NotFound
from ..deps import Operator, StoreDep
from ..openapi_refs import MISSION_LINKS, MissionId

router = APIRouter(prefix="/api/missions", tags=["missions"])


class MissionOut(BaseModel):
    id: str
    mission: Mission
    created_at: str
    updated_at: str


class MissionSummary(BaseModel):
    id: str
    name: str
    vehicles: int
    tasks: int
    created_at: str
    updated_at: str


class Created(BaseModel):
    id: str
    mission: Mission
    created_at: str
    updated_at: str


def _out(rec: MissionRecord) -> MissionOut:
    return MissionOut(id=rec.id, mission=Mission.model_validate(rec.doc), created_at=rec.created_at,
                      updated_at=rec.updated_at)


def mission_doc(m: Mission) -> dict:
    return m.model_dump(mode="json", exclude_none=True)


def new_mission_id() -> str:
    return "m-" + uuid.uuid4().hex[:12]


def load_mission(store: StoreDep, mission_id: str) -> tuple[MissionRecord, Mission]:
    rec = store.get_mission(mission_id)
    if rec is None:
        raise HTTPException(404, detail=f"no mission {mission_id!r}")
    return rec, Mission.model_validate(rec.doc)


@router.post("", status_code=status.HTTP_201_CREATED, response_model=Created, dependencies=[Operator],
             responses={201: {"description": "Stored", "links": MISSION_LINKS},
                        401: {"description": "no or wrong operator token"},
                        422: {"description": "invalid mission; the error names the field"}})
def create_mission(body: Mission, store: StoreDep) -> MissionOut:
    return _out(store.create_mission(new_mission_id(), mission_doc(body)))


@router.get("", response_model=list[MissionSummary])
def list_missions(store: StoreDep, limit: int = Query(200, ge=1, le=1000),
                        offset: int = Query(0, ge=0, le=1_000_000_000)) -> list[MissionSummary]:
    return [MissionSummary(id=r.id, name=r.doc.get("name", ""), vehicles=len(r.doc.get("vehicles", [])),
                           tasks=len(r.doc.get("tasks", [])), created_at=r.created_at, updated_at=r.updated_at)
            for r in store.list_missions(limit, offset)]


@router.get("/{mission_id}", response_model=MissionOut, responses={404: {"description": "no such mission"}})
def get_mission(mission_id: MissionId, store: StoreDep) -> MissionOut:
    rec, _ = load_mission(store, mission_id)
    return _out(rec)


@router.put("/{mission_id}", response_model=MissionOut, dependencies=[Operator],
            responses={401: {"description": "no or wrong operator token"}, 404: {"description": "no such mission"},
                       422: {"description": "invalid mission"}})
def replace_mission(mission_id: MissionId, body: Mission, store: StoreDep) -> MissionOut:
    try:
        return _out(store.update_mission(mission_id, mission_doc(body)))
    except NotFound:
        raise HTTPException(404, detail=f"no mission {mission_id!r}") from None


@router.delete("/{mission_id}", status_code=status.HTTP_204_NO_CONTENT, dependencies=[Operator],
               responses={401: {"description": "no or wrong operator token"}, 404: {"description": "no such mission"}})
def delete_mission(mission_id: MissionId, store: StoreDep) -> Response:
    if not store.delete_mission(mission_id):
        raise HTTPException(404, detail=f"no mission {mission_id!r}")
    return Response(status_code=204)
