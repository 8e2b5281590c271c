"""The plan document: what planning returns (contract v1), plus additive fields."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from .mission import LonLat

PlanStatus = Literal["solved", "unsolvable", "timeout", "error"]
ActionName = Literal["move", "survey", "sample", "communicate"]


class PlanStep(BaseModel):
    model_config = ConfigDict(populate_by_name=True, allow_inf_nan=False)

    vehicle: str
    action: ActionName
    task: str | None = None
    from_: str = Field(alias="from", description="A key of the plan's locations")
    to: str = Field(description="A key of the plan's locations")
    start_s: float = Field(description="Seconds from dispatch")
    duration_s: float
    energy_wh: float
    path: list[LonLat] | None = Field(None, description="Move and survey: the polyline followed")
    # additive fields
    popup_s: float | None = Field(
        None,
        description=(
            "Move: seconds of its duration spent surfacing for a GPS fix at its end (the PopUp DUNE runs "
            "after a long transit), 0 for none; null in plans made before this was planned"
        ),
    )
    loiter_join_s: float | None = Field(
        None,
        description=(
            "Sample: seconds of its duration spent running out to the loiter circle before the task's "
            "time on it starts; null in plans made before this was planned"
        ),
    )

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s


class DiagnosisIssue(BaseModel):
    """One reason the mission cannot be done as stated."""

    kind: Literal[
        "no_vehicle_with_payload",
        "not_enough_energy",
        "vehicle_unavailable",
        "shared_start",
        "too_large_for_engine",
        "jointly_infeasible",
        "engine_failure",
        "no_plan_found",
        # the chart (contract v1.2)
        "in_keep_out",
        "too_shallow",
        "no_workable_water",
        "unreachable",
    ]
    task: str | None = None
    vehicle: str | None = None
    message: str
    need_wh: float | None = Field(None, description="Energy the task needs on its best vehicle, Wh")
    have_wh: float | None = Field(None, description="Energy that vehicle has, Wh")
    area: str | None = Field(None, description="The keep-out area concerned (its id)")
    depth_m: float | None = Field(None, description="The known depth there, m")
    need_m: float | None = Field(None, description="The least depth the vehicle needs, m")


class Relaxation(BaseModel):
    """A change to the mission that makes it solvable (or more likely so), one click away."""

    kind: Literal["drop_task", "change_payload", "raise_battery", "enable_vehicle", "add_payload", "lower_min_depth",
                  "move_point", "other_vehicle"]
    task: str | None = None
    vehicle: str | None = None
    payload: str | None = None
    battery_wh: float | None = Field(None, description="raise_battery: the battery to set, Wh")
    min_depth_m: float | None = Field(None, description="lower_min_depth: the vehicle's min_depth_m to set, m")
    message: str
    verified: bool = Field(False, description="True when the relaxed mission was planned and solved")


class Diagnosis(BaseModel):
    summary: str
    issues: list[DiagnosisIssue] = Field(default_factory=list)
    relaxations: list[Relaxation] = Field(default_factory=list)
    infeasible_tasks: list[str] = Field(default_factory=list)


class CheckReport(BaseModel):
    valid: bool
    problems: list[str] = Field(default_factory=list)


class PlanDocument(BaseModel):
    model_config = ConfigDict(populate_by_name=True, allow_inf_nan=False)

    id: str
    mission_id: str
    status: PlanStatus
    engine: str
    makespan_s: float | None = None
    solve_time_s: float
    locations: dict[str, LonLat] = Field(default_factory=dict)
    steps: list[PlanStep] = Field(default_factory=list)
    diagnosis: Diagnosis | None = None
    # additive fields
    message: str | None = Field(None, description="What happened, in words (engine errors, time-outs)")
    lower_bound_s: float | None = Field(None, description="A proven lower bound on the makespan")
    first_plan_s: float | None = Field(None, description="Seconds until the engine's first valid plan")
    bound_status: Literal["complete", "timeout", "infeasible", "error", "skipped"] | None = Field(
        None,
        description=(
            "How far the lower bound got within the time limit: complete; timeout (cut off by the deadline, "
            "lower_bound_s is what was proven by then); infeasible; error; skipped (not asked for)"
        ),
    )
    timings_s: dict[str, float] = Field(
        default_factory=dict,
        description="Where the time limit went: compile_s, engine_s, bound_wait_s, decode_s, check_s, diagnosis_s",
    )
    created_at: str | None = None
    check: CheckReport | None = Field(None, description="The rule checker's verdict on this plan")
    notes: list[str] = Field(
        default_factory=list,
        description="What the operator should know about how the vehicles will do this plan, in words "
        "(e.g. a vehicle without an altimeter surveying at a depth instead of an altitude)",
    )
    improvements: list[dict[str, float]] = Field(
        default_factory=list, description="Anytime progress: [{t_s, makespan_s}] as better plans were found"
    )
    robustness: dict[str, float | int | str | None] | None = Field(
        None,
        description=(
            "When planning preferred the best p90: this plan's Monte-Carlo evaluation in the simulated sea "
            "(p50_makespan_s, p90_makespan_s, runs, sea, candidates, rank)"
        ),
    )
