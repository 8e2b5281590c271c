"""Health, engines, payload catalogue, coverage figures, who-am-I."""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, HTTPException
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field

from ...core.coverage import plan_coverage
from ...core.engines import registry
from ...core.geo import LocalFrame
from ...models import catalogue
from ...models.mission import PayloadName, PolygonGeometry
from ..deps import Reader, RoleDep, State

router = APIRouter(prefix="/api", tags=["system"])


class EngineOut(BaseModel):
    name: str
    available: bool
    detail: str
    description: str


class EnginesOut(BaseModel):
    auto: str | None = Field(description="The engine `auto` resolves to")
    engines: list[EngineOut]


class HealthOut(BaseModel):
    status: str
    can_plan: bool
    engines: dict[str, bool]
    schema_version: int
    planner_load: dict[str, int]


@router.get("/health", response_model=HealthOut, responses={503: {"model": HealthOut}})
async def health(state: State) -> JSONResponse | HealthOut:
    engines = await asyncio.to_thread(registry.available)
    can = any(e.available for e in engines)
    out = HealthOut(status="ok" if can else "cannot plan", can_plan=can,
                    engines={e.name: e.available for e in engines},
                    schema_version=state.store.schema_version, planner_load=state.pool.load)
    return out if can else JSONResponse(out.model_dump(), status_code=503)


@router.get("/engines", response_model=EnginesOut, dependencies=[Reader])
async def engines() -> EnginesOut:
    infos = await asyncio.to_thread(registry.available)
    return EnginesOut(auto=registry.auto_engine(),
                      engines=[EngineOut(name=e.name, available=e.available, detail=e.detail,
                                         description=e.description) for e in infos])


@router.get("/payloads", response_model=dict[str, catalogue.PayloadSpec], dependencies=[Reader])
async def payloads() -> dict[str, catalogue.PayloadSpec]:
    return catalogue.BUILTIN_PAYLOADS


class CoverageIn(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    area: PolygonGeometry
    payload: PayloadName
    speed_mps: float = Field(1.0, gt=0, le=10)
    payloads: dict[PayloadName, catalogue.PayloadSpec] | None = Field(
        None, description="Extends the built-in payload catalogue for this request")


class CoverageOut(BaseModel):
    area_m2: float
    path_length_m: float
    spacing_m: float
    lines: int
    cells: int
    heading_deg: float
    duration_s: float
    coverage: float
    path: list[tuple[float, float]]


@router.post("/coverage", response_model=CoverageOut, dependencies=[Reader])
async def coverage(body: CoverageIn) -> CoverageOut:
    """Live per-task figures for the console: the survey path a payload would fly over an area."""
    cat = dict(catalogue.BUILTIN_PAYLOADS)
    cat.update(body.payloads or {})
    spec = cat.get(body.payload)
    if spec is None:
        raise HTTPException(422, detail=[{"loc": ["body", "payload"], "msg": f"{body.payload!r} is not in the "
                                          "payload catalogue", "type": "value_error"}])
    poly = body.area.to_shapely()
    frame = LocalFrame(poly.centroid.x, poly.centroid.y)

    def run() -> CoverageOut:
        xy = frame.geom_to_xy(poly)
        cov = plan_coverage(xy, spec.swath_m)  # type: ignore[arg-type]
        return CoverageOut(area_m2=xy.area, path_length_m=cov.length_m, spacing_m=cov.spacing_m, lines=cov.lines,
                           cells=cov.cells, heading_deg=cov.heading_deg, duration_s=cov.length_m / body.speed_mps,
                           coverage=cov.coverage, path=frame.path_to_lonlat(cov.path))

    try:
        return await asyncio.to_thread(run)
    except ValueError as e:
        raise HTTPException(422, detail=[{"loc": ["body", "area"], "msg": str(e), "type": "value_error"}]) from e


class WhoAmI(BaseModel):
    role: str


@router.get("/auth/whoami", response_model=WhoAmI)
async def whoami(role: RoleDep) -> WhoAmI:
    return WhoAmI(role=role)
