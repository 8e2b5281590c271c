"""The IMC systems heard lately (contract v1.1, "Real vehicles over IMC")."""

from __future__ import annotations

import time
from typing import Literal

from fastapi import APIRouter
from pydantic import BaseModel, ConfigDict, Field

from ...execution.imc_link import ImcSystemState
from ..deps import State

router = APIRouter(prefix="/api", tags=["vehicles"])

OpMode = Literal["SERVICE", "CALIBRATION", "ERROR", "MANEUVER", "EXTERNAL", "BOOT"]
PlanStateName = Literal["BLOCKED", "READY", "INITIALIZING", "EXECUTING"]


class ImcPlanState(BaseModel):
    model_config = ConfigDict(json_schema_serialization_defaults_required=True)  # all sent: all required

    state: PlanStateName = Field(description="The vehicle's plan supervisor (PlanControlState)")
    plan_id: str = Field(max_length=256, description="The plan it runs or ran last; empty when none")
    man_id: str = Field(max_length=256, description="The maneuver it executes; Pierside's ids name the plan step")
    progress: float | None = Field(None, ge=0, le=100, description="Percent of the plan done, when it says")
    eta_s: float | None = Field(None, ge=0, le=10_000_000, description="Seconds to the plan's end, when it says")
    last_outcome: Literal["NONE", "SUCCESS", "FAILURE"] = "NONE"


class ImcFuel(BaseModel):
    pct: float = Field(ge=0, le=100)
    confidence: float | None = Field(None, ge=0, le=100)


class ImcGps(BaseModel):
    model_config = ConfigDict(json_schema_serialization_defaults_required=True)

    valid_pos: bool = Field(description="GpsFix validity has VALID_POS")
    fix_type: str = Field(max_length=32, description="STANDALONE, DIFFERENTIAL, DEAD_RECKONING, ...")
    satellites: int = Field(ge=0, le=255)
    hdop: float | None = Field(None, ge=0, le=1_000)
    age_s: float = Field(ge=0, le=1e9, description="Seconds since this GpsFix came")


class ImcSystem(BaseModel):
    model_config = ConfigDict(json_schema_serialization_defaults_required=True)  # all sent: all required

    name: str = Field(max_length=256, description="Announce sys_name (else the vehicle's log-book name or the "
                                                  "IMC address table)")
    imc_id: int = Field(ge=0, le=0xFFFF)
    address: str = Field(max_length=64, description="host:port it sends from (a configured peer)")
    last_heard_s: float = Field(ge=0, le=1e9, description="Seconds since its last datagram")
    position: list[float] | None = Field(None, min_length=2, max_length=2, description="[lon, lat] (EstimatedState)")
    depth_m: float | None = Field(None, ge=-100, le=20_000)
    altitude_m: float | None = Field(None, ge=0, le=20_000, description="Above the bottom; None without a reading")
    heading_deg: float | None = Field(None, ge=0, le=360)
    speed_mps: float | None = Field(None, ge=0, le=1_000)
    op_mode: OpMode | None = Field(None, description="VehicleState op_mode")
    last_error: str | None = Field(None, max_length=2_000)
    plan: ImcPlanState
    entities: list[str] | None = Field(None, max_length=1_000, description="Entity labels (EntityList)")
    fuel_pct: float | None = Field(None, ge=0, le=100, description="FuelLevel, when the vehicle sends it")
    commanded: bool = Field(description="This server sent it a plan command since it started")
    gps: ImcGps | None = Field(None, description="Its last GpsFix (at most one a second is read)")
    clock_rate: float | None = Field(None, ge=0, le=1e6, description=(
        "Its clock's seconds per second of ours, from its message timestamps (1 at sea; DUNE's --mult on a "
        "simulated vehicle); null until heard for a few seconds"))
    clock_offset_s: float | None = Field(None, ge=-1e12, le=1e12,
                                         description="Its clock minus ours at its last message, s")


def _out(s: ImcSystemState, commanded: set[int]) -> ImcSystem:
    p, g, rate, now = s.plan, s.gps, s.clock_rate, time.monotonic()
    return ImcSystem(
        name=s.name, imc_id=s.imc_id, address=s.address, last_heard_s=round(min(s.last_heard_s(), 1e9), 1),
        position=list(s.position) if s.position else None, depth_m=None if s.depth_m is None else min(20_000.0, max(-100.0, s.depth_m)),
        altitude_m=None if s.altitude_m is None else min(20_000.0, s.altitude_m),
        heading_deg=s.heading_deg, speed_mps=None if s.speed_mps is None else min(1_000.0, s.speed_mps),
        op_mode=s.op_mode if s.op_mode in OpMode.__args__ else None,  # type: ignore[attr-defined]
        last_error=(s.last_error or None) and s.last_error[:2_000],
        plan=ImcPlanState(state=p.state if p.state in PlanStateName.__args__ else "BLOCKED",  # type: ignore[attr-defined]
                          plan_id=p.plan_id[:256], man_id=p.man_id[:256],
                          progress=None if p.progress is None else min(100.0, max(0.0, p.progress)),
                          eta_s=None if p.eta_s is None else min(10_000_000.0, max(0.0, p.eta_s)),
                          last_outcome=p.last_outcome if p.last_outcome in ("NONE", "SUCCESS", "FAILURE") else "NONE"),
        entities=sorted(s.entities)[:1_000] if s.entities is not None else None,
        fuel_pct=None if s.fuel_pct is None else min(100.0, max(0.0, s.fuel_pct)),
        commanded=s.imc_id in commanded,
        gps=None if g is None else ImcGps(valid_pos=g.valid_pos, fix_type=g.fix_type[:32],
                                          satellites=min(255, max(0, g.satellites)),
                                          hdop=None if g.hdop is None else min(1_000.0, max(0.0, g.hdop)),
                                          age_s=round(min(1e9, max(0.0, now - g.received)), 1)),
        clock_rate=None if rate is None else round(min(1e6, max(0.0, rate)), 4),
        clock_offset_s=None if s.clock_offset_s is None else round(min(1e12, max(-1e12, s.clock_offset_s)), 3),
    )


@router.get("/systems", response_model=list[ImcSystem], summary="IMC systems heard (real vehicles)")
async def systems(state: State) -> list[ImcSystem]:
    link = state.imc
    if link is None:
        return []
    return [_out(s, link.commanded) for s in sorted(link.systems.values(), key=lambda s: s.name)]
