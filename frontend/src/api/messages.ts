// The server's WebSocket messages and the real-vehicle views the console reads.
//
// TO BE REPLACED BY THE GENERATED UNION: the server is turning these messages into pydantic
// models (one discriminated union on `type`, named schemas in /openapi.json). When they appear,
// `make api-types` puts them in schema.d.ts; then each alias below becomes
// `components['schemas']['...']` and this file keeps only the names. Everything else in the
// console imports from here, so that swap touches this file alone. The fields below are the
// ones the server sends today (execution/manager.py `_publish_state`, `_emit`, `_emit_other`,
// `_finish`; api/routes/executions.py `execution_ws`; api/planning.py `run_plan`), plus the
// `vehicle` notices of the IMC link (contract v1.1).
import type { DiscrepancyRow, ExecutionStatus, LonLat, PlanStatus, VehicleState } from './models';

/** Every message carries these once published on an execution's stream. */
interface Sequenced {
  execution_id?: string;
  seq?: number;
}

/** The fleet's state now: first on every connection, then a few times a second. */
export interface StateMessage {
  type: 'state';
  execution_id: string;
  status: ExecutionStatus;
  sim_time_s: number;
  vehicles: Record<string, VehicleState>;
  progress?: Record<string, unknown> | null;
  plan_id: string;
  predicted_delay_s?: number | null;
  replanning?: boolean;
}

/** A plan step started, ended or was cut short (a replan, an abort). */
export interface StepEvent extends Sequenced {
  type: 'event';
  kind: 'start' | 'end' | 'abandoned';
  vehicle: string;
  action: string;
  task: string | null;
  step: number;
  plan_id: string;
  planned_start_s: number;
  planned_end_s: number;
  actual_s: number;
  sim_time_s: number;
  actual_start_s?: number;
  actual_duration_s?: number;
  planned_duration_s?: number;
  delta_s?: number;
  late_s?: number;
}

/** A vehicle ran out of energy: it stops where it is. */
export interface BatteryEmptyEvent extends Sequenced {
  type: 'event';
  kind: 'battery_empty';
  vehicle: string;
  plan_id: string;
  actual_s: number;
  sim_time_s: number;
}

/** The end of a replan: `replanned` when the fleet switched to the new plan, `replan_failed`
 * when the planner gave no plan (the old one goes on). */
export interface ReplanEvent extends Sequenced {
  type: 'event';
  kind: 'replanned' | 'replan_failed';
  at_s: number;
  plan_id: string;
  mission_id: string;
  status: PlanStatus;
  engine: string;
  makespan_s: number | null;
  tasks: number;
  switched: boolean;
  sim_time_s: number;
  actual_s: number;
  message: string;
}

export type ExecutionEvent = StepEvent | BatteryEmptyEvent | ReplanEvent;

/** A vehicle's predicted delay passed the execution's threshold. */
export interface AlertMessage extends Sequenced {
  type: 'alert';
  vehicle: string;
  predicted_delay_s: number;
  threshold_s: number;
  predicted_end_s: number;
  planned_end_s: number;
  predicted_makespan_s: number;
  planned_makespan_s: number;
  sim_time_s: number;
  plan_id: string;
  message: string;
}

/** A replan proposal attached to a drift alert: a stored, solved plan of a stored mission,
 * planned from the fleet's state at `at_s` and not switched to. The plan's times count from
 * `at_s`; `predicted_end_s` and `current_predicted_end_s` are execution (sim) times. */
export interface ReplanProposal {
  at_s: number;
  plan_id: string;
  mission_id: string;
  makespan_s: number;
  predicted_end_s: number;
  current_predicted_end_s: number | null;
  gain_s: number | null;
  message: string;
}

export interface ProposalMessage extends ReplanProposal, Sequenced {
  type: 'proposal';
}

/** The end of the execution (live, or at once when a finished one is watched). */
export interface DoneMessage extends Sequenced {
  type: 'done';
  status: ExecutionStatus;
  sim_time_s: number;
  makespan_s?: number;
  planned_makespan_s?: number;
  discrepancy?: DiscrepancyRow[];
  delivered_tasks?: string[] | null;
  message?: string | null;
}

/** What a real vehicle's link said (IMC): dispatch answers, plan ends, errors, contact. */
export type VehicleNoticeKind =
  | 'dispatched'
  | 'dispatch_failed'
  | 'plan_completed'
  | 'plan_failed'
  | 'vehicle_error'
  | 'contact_lost'
  | 'contact_regained'
  | 'entity_missing';

export interface VehicleMessage extends Sequenced {
  type: 'vehicle';
  kind: VehicleNoticeKind;
  /** the plan's vehicle */
  vehicle: string;
  /** the IMC system it is bound to */
  system: string;
  message: string;
  t_s: number;
}

export type ExecutionMessage = StateMessage | ExecutionEvent | AlertMessage | ProposalMessage | DoneMessage | VehicleMessage;

/** What GET /api/executions/{id}/events returns: everything published but `state`. */
export type StoredExecutionMessage = Exclude<ExecutionMessage, StateMessage>;

// -- planning progress (ws/missions/{id}/progress) --

export interface ProgressStarted {
  type: 'started';
  plan_id: string;
  engine: string;
  time_limit_s: number;
}

export interface ProgressImproved {
  type: 'progress';
  plan_id: string;
  engine: string;
  t_s: number;
  makespan_s: number;
}

export interface ProgressDone {
  type: 'done';
  plan_id: string;
  status: PlanStatus;
  makespan_s: number | null;
}

export type ProgressMessage = ProgressStarted | ProgressImproved | ProgressDone;

// -- real vehicles (GET /api/systems) --

export interface SystemPlanState {
  state: string;
  plan_id: string | null;
  man_id: string | null;
  progress: number | null;
  eta_s: number | null;
}

/** A system heard on the IMC link (contract v1.1). */
export interface SystemView {
  name: string;
  imc_id: number;
  address: string;
  last_heard_s: number;
  position: LonLat | null;
  depth_m: number | null;
  altitude_m: number | null;
  heading_deg: number | null;
  speed_mps: number | null;
  op_mode: string | null;
  last_error: string | null;
  entities: string[];
  fuel_pct: number | null;
  plan: SystemPlanState | null;
}

/** Dispatch to the real fleet: each plan vehicle bound to a system. */
export interface FleetDispatchRequest {
  fleet: 'imc';
  vehicles: Record<string, string>;
  time_scale: number;
}
