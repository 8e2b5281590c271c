"""What the executive shows and says: execution views and every WebSocket message, as models.

The execution routes answer these models and the WebSockets send them; the console's types are
generated from the OpenAPI document, where each message appears as a named schema (see
`api/openapi.py`). Messages are built here and serialised one way (`wire`), for live streams,
stored events and replays alike.

Times are seconds of the execution's clock (simulated seconds on the simulated fleet, the
vehicles' own seconds on real ones: each vehicle's message timestamps since its dispatch, never
our wall clock times a multiplier) since it started; positions are WGS84 [lon, lat].
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter

ExecutionStatus = Literal["running", "done", "aborted", "interrupted", "failed"]
FleetName = Literal["sim", "imc"]
StepStatus = Literal["pending", "running", "done", "abandoned", "cancelled"]
VehicleStatus = Literal["idle", "active", "done", "battery_empty", "aborted", "failed"]


class _Model(BaseModel):
    # Every field is present in what the server sends (defaults filled), so the console's generated
    # types say so: in serialization mode a field with a default is required, not optional.
    model_config = ConfigDict(extra="forbid", json_schema_serialization_defaults_required=True)


# -- views --------------------------------------------------------------------------------------
class VehicleView(_Model):
    """One vehicle as the executive sees it now."""

    position: list[float] = Field(description="[lon, lat]")
    depth_m: float
    battery_wh: float
    action: str | None = Field(None, description="move | survey | sample | communicate | wait; null when idle")
    task: str | None = None
    heading_deg: float | None = None
    speed_mps: float | None = Field(None, description="Speed over ground")
    step: int | None = Field(None, description="The plan step in progress")
    maneuver: str | None = Field(None, description="The IMC maneuver in progress (Goto, FollowPath, ...)")
    phase: str | None = Field(None, description="dive | transit | survey | surface | gps-fix | loiter | wait ...")
    payload_on: str | None = None
    status: VehicleStatus | None = None
    holding: list[str] = Field(default_factory=list, description="Tasks whose data is on board, not delivered")
    delivered: list[str] = Field(default_factory=list, description="Tasks whose data it delivered")
    energy_used_wh: float | None = None
    distance_m: float | None = None
    # real vehicles (fleet imc)
    system: str | None = Field(None, description="The IMC system this plan vehicle is bound to")
    op_mode: str | None = Field(None, description="VehicleState op mode (SERVICE, MANEUVER, ERROR, ...)")
    plan_state: str | None = Field(None, description="PlanControlState state (READY, EXECUTING, BLOCKED, ...)")
    last_heard_s: float | None = Field(None, description="Seconds since the system was last heard")
    altitude_m: float | None = Field(None, description="Height above the bottom, where measured")


class StepRecordView(_Model):
    """One plan step: planned and actual times (plan_no: which plan switched in, 0 the first)."""

    plan_no: int
    plan_id: str
    step: int
    vehicle: str
    action: str
    task: str | None = None
    planned_start_s: float
    planned_duration_s: float
    actual_start_s: float | None = None
    actual_end_s: float | None = None
    status: StepStatus
    waited_s: float = 0.0


class DiscrepancyRow(_Model):
    """The paper's Table I: actual minus planned duration per vehicle and action type."""

    vehicle: str
    action: str
    count: int
    mean_s: float = Field(description="Mean of actual minus planned duration, s")
    std_s: float = Field(description="Standard deviation of actual minus planned duration, s")


class Progress(_Model):
    steps_done: int
    steps_total: int
    fraction: float
    delivered_tasks: list[str] = Field(default_factory=list)
    tasks_total: int = Field(description=("The execution's tasks: those of the plan it started with, the ones "
                                          "replans added, not the ones a replan's `tasks` left out"))
    tasks_left: list[str] = Field(default_factory=list, description="The execution's tasks not delivered yet")


class Alert(_Model):
    """A vehicle's predicted delay passed the operator's threshold (again at 2x, 3x, ...); or, on real
    vehicles, a vehicle's part failed (at once, in its own words; `threshold_s` 0) or its contact was
    lost past the threshold (`threshold_s`, seconds of our clock; the message says its last position and
    how long ago). The prediction fields are the vehicle's prediction at that moment."""

    vehicle: str
    predicted_delay_s: float
    threshold_s: float
    predicted_end_s: float
    planned_end_s: float
    predicted_makespan_s: float
    planned_makespan_s: float
    sim_time_s: float
    plan_id: str
    message: str


class ReplanAssignment(_Model):
    """What one vehicle gets from a replan: the tasks it is to collect and the data it carries home."""

    vehicle: str
    takes_work: bool = Field(description="It is one of the vehicles the replan gives work to")
    status: VehicleStatus | None = Field(None, description="Its part's status when it was planned")
    tasks: list[str] = Field(default_factory=list, description="Tasks it surveys or samples in the new plan")
    delivers: list[str] = Field(default_factory=list,
                                description="Data already on board it carries home and communicates")
    steps: int = 0
    end_s: float | None = Field(None, description="When its part of the new plan ends, s of the new plan")


class HeldLeft(_Model):
    """A task whose data is on board a vehicle that takes no work: not collected again, not delivered
    by this plan (bring that vehicle home to deliver it)."""

    task: str
    vehicle: str
    message: str


class Proposal(_Model):
    """A replan stored but not switched to: planned at a drift alert, or asked for by the operator
    (`preview`, POST /api/executions/{id}/replan/preview) to be confirmed with
    POST /api/executions/{id}/switch. Who takes work and what each vehicle gets are named."""

    at_s: float
    plan_id: str
    mission_id: str
    makespan_s: float
    predicted_end_s: float
    current_predicted_end_s: float | None = None
    gain_s: float | None = None
    message: str
    preview: bool = Field(False, description="Asked for by the operator (a preview to confirm), not at an alert")
    vehicles: list[str] = Field(default_factory=list, description="The vehicles it gives work to")
    assignments: list[ReplanAssignment] = Field(default_factory=list, description="Per vehicle, what it gets")
    left: list[HeldLeft] = Field(default_factory=list, description="Data held by vehicles that take no work")


class FleetAtReplan(_Model):
    position: list[float]
    battery_wh: float
    available: bool


class ReplanEntry(_Model):
    """One replan: when, the plan it gave, and whether the execution switched to it."""

    at_s: float
    plan_id: str
    mission_id: str
    status: str
    engine: str
    makespan_s: float | None = None
    tasks: int
    switched: bool
    fleet: dict[str, FleetAtReplan] = Field(default_factory=dict)
    vehicles: list[str] | None = Field(None, description="The vehicles it gave work to (null: before this was kept)")


class PlanSwitch(_Model):
    """A plan the fleet followed, from `offset_s` of the execution's clock."""

    plan_id: str
    mission_id: str
    offset_s: float
    timed: bool = False
    padding_s: float = 0.0
    vehicles: list[str] | None = Field(None, description=("The vehicles it was given to (null: all); the others "
                                                           "went on with the parts they had"))
    home: bool = Field(False, description=("A vehicle's way home (POST .../vehicles/{vehicle}/home): the "
                                           "execution's plan stays the one before"))


# -- pre-flight (real vehicles) ----------------------------------------------------------------------
PreflightStatus = Literal["pass", "warn", "fail", "not_reported"]
PreflightItemName = Literal["heard", "op_mode", "plan", "gps", "fuel", "entities", "position", "clock", "chart"]


class PreflightItem(_Model):
    """One check of one vehicle, with the figure behind it."""

    item: PreflightItemName = Field(description=(
        "heard: last datagram within a few seconds; op_mode: VehicleState SERVICE; plan: no plan running "
        "(PlanControlState); gps: a valid GpsFix; fuel: FuelLevel covers the part and a reserve; entities: "
        "the payload entities the part switches are in its EntityList; position: near the part's start; "
        "clock: its message timestamps near our clock; chart: the part's paths against the mission's chart (keep-out "
        "areas, the water against its min_depth_m; not_reported where depth is not known)"))
    status: PreflightStatus = Field(description=(
        "pass; warn (dispatch needs the operator's confirmation); fail (dispatch is refused); not_reported "
        "(the vehicle does not send it: said, neither a warning nor a fail)"))
    message: str = Field(description="What was found, in words, with its figures")
    value: float | None = Field(None, description="The figure checked (in `unit`), when there is one")
    unit: str | None = Field(None, description="s, m, Wh, percent, x (a clock rate), ...")
    limit: float | None = Field(None, description="The threshold the figure was held against (in `unit`)")


class PreflightVehicle(_Model):
    vehicle: str = Field(description="The plan vehicle")
    system: str = Field(description="The IMC system it is bound to")
    imc_id: int | None = Field(None, description="Its IMC id, when heard")
    status: PreflightStatus = Field(description="Its worst item (not_reported counts as pass)")
    items: list[PreflightItem]


class PreflightReport(_Model):
    """The pre-flight checklist of a dispatch to real vehicles, computed from the plan and each bound
    vehicle's own messages. A `fail` refuses the dispatch (409 naming the vehicle and the item); a
    `warn` needs `confirm_warnings` and `confirmed_by`, and the confirmation is recorded."""

    plan_id: str
    checked_at: str = Field(description="ISO 8601, when the check was made")
    status: Literal["pass", "warn", "fail"]
    vehicles: list[PreflightVehicle]
    failures: list[str] = Field(default_factory=list, description="'vehicle (system) item: message' per fail")
    warnings: list[str] = Field(default_factory=list, description="'vehicle (system) item: message' per warning")
    confirmed_by: str | None = Field(None, description="Who confirmed the warnings (set on a dispatched execution)")
    confirmed_at: str | None = None


class VehicleClock(_Model):
    """A real vehicle's clock, which times its part of the execution."""

    system: str
    rate: float | None = Field(None, description=("Its clock's seconds per second of ours (1 at sea; DUNE's "
                                                  "--mult on a simulated vehicle); null until measured"))
    offset_s: float | None = Field(None, description="Its clock minus ours, s, at its last message")
    dispatched_at: float | None = Field(None, description=("Its clock (Unix s as it counts them) when its part "
                                                           "was sent: t = 0 of its part"))
    t_s: float | None = Field(None, description="Its clock since then, s: where its part of the execution is")


class ExecutionView(_Model):
    id: str
    plan_id: str = Field(description="The plan executed now (the latest switched in)")
    original_plan_id: str
    mission_id: str | None = None
    status: ExecutionStatus
    fleet: FleetName = "sim"
    bindings: dict[str, str] = Field(default_factory=dict, description="imc: plan vehicle -> IMC system name")
    sim_time_s: float
    vehicles: dict[str, VehicleView] = Field(default_factory=dict)
    discrepancy: list[DiscrepancyRow] = Field(default_factory=list)
    time_scale: float | None = None
    seed: int | None = None
    sea: str | None = None
    timed: bool = False
    padding_s: float = 0.0
    alert_delay_s: float | None = None
    progress: Progress | None = None
    delivered_tasks: list[str] = Field(default_factory=list)
    held_tasks: dict[str, list[str]] = Field(default_factory=dict)
    planned_makespan_s: float | None = None
    predicted_makespan_s: float | None = None
    predicted_delay_s: float | None = None
    actual_makespan_s: float | None = Field(None, description="Set once the execution is over")
    plans: list[PlanSwitch] = Field(default_factory=list)
    replans: list[ReplanEntry] = Field(default_factory=list)
    replanning: bool = False
    alerts: list[Alert] = Field(default_factory=list)
    lag_s: float = Field(0.0, description="How far the fleet's clock is behind the wall clock, real s")
    message: str | None = None
    proposal: Proposal | None = None
    stopped: list[str] = Field(default_factory=list, description=(
        "Vehicles the operator stopped or whose part failed: a replan gives them no work unless its "
        "`vehicles` names them"))
    stopping: dict[str, str] = Field(default_factory=dict, description=(
        "Stops sent and not acknowledged yet, or never acknowledged (vehicle -> what is known): such a "
        "vehicle may still run its part"))
    preflight: PreflightReport | None = Field(None, description="imc: the pre-flight check it was dispatched on")
    clocks: dict[str, VehicleClock] = Field(default_factory=dict,
                                            description="imc: each plan vehicle's clock, which times its part")
    created_at: str
    updated_at: str
    steps: list[StepRecordView] | None = Field(None, description="Every step's record (with ?steps=true)")


class ExecutionSummary(_Model):
    id: str
    plan_id: str
    status: ExecutionStatus
    fleet: FleetName = "sim"
    sim_time_s: float | None = None
    sea: str | None = None
    time_scale: float | None = None
    seed: int | None = None
    progress: Progress | None = None
    created_at: str
    updated_at: str


# -- execution messages (WebSocket /ws/executions/{id}, GET /api/executions/{id}/events) -----------
class _Message(_Model):
    execution_id: str
    seq: int | None = Field(None, description="Position in the execution's stored stream (null: not stored)")


class StateMessage(_Message):
    """The fleet now: first on connecting, then every 2 s of execution time (at most 5 per s)."""

    type: Literal["state"] = "state"
    status: ExecutionStatus
    sim_time_s: float
    vehicles: dict[str, VehicleView]
    progress: Progress | None = None
    plan_id: str
    predicted_delay_s: float | None = None
    replanning: bool = False


EventKind = Literal["start", "end", "abandoned", "replanned", "replan_failed", "battery_empty", "preflight",
                    "stopped", "emergency_abort", "home"]


class EventMessage(_Message):
    """A step started, ended or was abandoned; a replan switched (or not); a battery ran out; the
    pre-flight check the execution was dispatched on (with who confirmed its warnings); the operator
    stopped a vehicle's plan (`stopped`: PlanControl STOP) or aborted it (`emergency_abort`: IMC
    Abort, the vehicle stops and surfaces); a stopped or failed vehicle was sent home (`home`: its
    own plan to its depot, delivering the data it holds)."""

    type: Literal["event"] = "event"
    kind: EventKind
    vehicle: str | None = None
    action: str | None = None
    task: str | None = None
    step: int | None = None
    plan_id: str | None = None
    planned_start_s: float | None = None
    planned_end_s: float | None = None
    actual_s: float
    sim_time_s: float
    actual_start_s: float | None = None
    actual_duration_s: float | None = None
    planned_duration_s: float | None = None
    delta_s: float | None = Field(None, description="Actual minus planned duration, s")
    late_s: float | None = Field(None, description="Actual minus planned end, s")
    # replanned | replan_failed
    at_s: float | None = None
    mission_id: str | None = None
    status: str | None = None
    engine: str | None = None
    makespan_s: float | None = None
    tasks: int | None = None
    switched: bool | None = None
    message: str | None = None


class AlertMessage(Alert, _Message):
    type: Literal["alert"] = "alert"


class ProposalMessage(Proposal, _Message):
    type: Literal["proposal"] = "proposal"


class DoneMessage(_Message):
    """The execution ended; live and replayed streams end with it alike."""

    type: Literal["done"] = "done"
    status: ExecutionStatus
    sim_time_s: float
    makespan_s: float | None = None
    planned_makespan_s: float | None = None
    discrepancy: list[DiscrepancyRow] = Field(default_factory=list)
    delivered_tasks: list[str] = Field(default_factory=list)
    tasks_left: list[str] = Field(default_factory=list, description="The execution's tasks never delivered")
    message: str | None = None


VehicleNoticeKind = Literal["dispatched", "dispatch_failed", "plan_completed", "plan_failed", "vehicle_error",
                            "contact_lost", "contact_regained", "entity_missing", "onboard"]


class OnboardArea(_Model):
    """DUNE's operating area: a rectangle centred at (lat, lon), `length_m` along `orientation_deg`
    (0: north-south), `width_m` across it."""

    lat: float
    lon: float
    orientation_deg: float
    width_m: float
    length_m: float


class OnboardLimits(_Model):
    """A vehicle's operational limits (IMC OperationalLimits); null: that limit is not set."""

    max_depth_m: float | None = None
    min_altitude_m: float | None = None
    max_altitude_m: float | None = None
    min_speed_mps: float | None = None
    max_speed_mps: float | None = None
    max_vrate_mps: float | None = None
    area: OnboardArea | None = None


class VehicleOnboard(_Model):
    """What a real vehicle holds on board before its part starts (docs/dune.md, "Limits on board and
    the plan database"): its operational limits, as derived from its part and the chart, as sent, and
    as the vehicle read them back; its part and the lost-comms plan in its plan database (PlanDB),
    each read back equal to what was sent."""

    plan_id: str = Field(description="Its part, stored in its plan database and started from there by id")
    plan_md5: str | None = Field(None, description="The md5 the vehicle computed of the part it stored")
    limits_derived: OnboardLimits = Field(description="From its part of the plan and the mission's chart")
    limits_sent: OnboardLimits | None = Field(None, description=(
        "The derived ones, and where none was derived (max altitude, min speed, ...) what it had"))
    limits_read_back: OnboardLimits | None = Field(None, description="What the vehicle says it holds now")
    limits_before: OnboardLimits | None = Field(None, description="What it held before")
    lost_comms_plan_id: str | None = Field(None, description=(
        "lost_comms when stored: the plan its lost-comms supervisor starts after a failed plan and no "
        "console's Heartbeat for its timeout"))
    lost_comms_md5: str | None = None
    lost_comms_point: tuple[float, float] | None = Field(None, description=(
        "[lon, lat] where lost_comms takes it, at the surface, to keep station"))
    lost_comms_supervisor: bool | None = Field(None, description=(
        "Its EntityList names the lost-comms supervisor (null: the EntityList was not heard)"))
    notes: list[str] = Field(default_factory=list, description="Where each limit comes from, what was done")


class VehicleMessage(_Message):
    """What a real vehicle's link said (fleet imc), for the operator; `onboard` (kind onboard, one per
    vehicle at each dispatch) is what it holds on board before its part starts."""

    type: Literal["vehicle"] = "vehicle"
    kind: VehicleNoticeKind
    vehicle: str
    system: str | None = None
    message: str
    t_s: float
    onboard: VehicleOnboard | None = None


ExecutionMessage = Annotated[
    StateMessage | EventMessage | AlertMessage | ProposalMessage | DoneMessage | VehicleMessage,
    Field(discriminator="type"),
]
EXECUTION_MESSAGES = TypeAdapter(ExecutionMessage)


# -- planning progress (WebSocket /ws/missions/{id}/progress) ----------------------------------------
class PlanningStarted(_Model):
    type: Literal["started"] = "started"
    plan_id: str
    engine: str
    time_limit_s: float


class PlanningProgress(_Model):
    """An improvement: the engine's best makespan so far, `t_s` into the solve."""

    type: Literal["progress"] = "progress"
    plan_id: str
    engine: str
    t_s: float
    makespan_s: float


class PlanningDone(_Model):
    type: Literal["done"] = "done"
    plan_id: str
    status: str
    makespan_s: float | None = None


PlanningMessage = Annotated[PlanningStarted | PlanningProgress | PlanningDone, Field(discriminator="type")]
PLANNING_MESSAGES = TypeAdapter(PlanningMessage)

MESSAGE_SCHEMAS: dict[str, TypeAdapter[Any]] = {"ExecutionMessage": EXECUTION_MESSAGES,
                                                "PlanningMessage": PLANNING_MESSAGES}


def wire(msg: BaseModel) -> dict[str, Any]:
    """The one serialisation of a message: what the bus carries, the store keeps, the socket sends."""
    return msg.model_dump(mode="json")


def parse_message(doc: dict[str, Any]) -> dict[str, Any]:
    """A stored message read back, checked against the union and serialised as it was sent."""
    return wire(EXECUTION_MESSAGES.validate_python(doc))
