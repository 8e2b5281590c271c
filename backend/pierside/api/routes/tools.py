"""Mission transformations the console offers before storing: nothing here changes the store."""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, HTTPException
from pydantic import BaseModel, ConfigDict, Field

from ...core.split import split_long_surveys
from ...models.mission import Mission

router = APIRouter(prefix="/api/tools", tags=["tools"])


class SplitIn(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    mission: Mission
    max_survey_s: float = Field(1800.0, gt=60, le=86_400, description="Longest survey one vehicle should fly, s")


class SplitOut(BaseModel):
    mission: Mission
    parts: dict[str, list[str]] = Field(description="Original survey task id -> the ids of its parts")


@router.post("/split-surveys", response_model=SplitOut,
             responses={422: {"description": "invalid mission, or an area that cannot be split"}})
async def split_surveys(body: SplitIn) -> SplitOut:
    """Replace each survey longer than `max_survey_s` by equal parts that different vehicles can take."""
    try:
        mission, parts = await asyncio.to_thread(split_long_surveys, body.mission, body.max_survey_s)
    except ValueError as e:
        raise HTTPException(422, detail=[{"loc": ["body", "mission", "tasks"], "msg": str(e),
                                          "type": "value_error"}]) from e
    return SplitOut(mission=mission, parts=parts)
