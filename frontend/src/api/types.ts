// Typed models of the Pierside public contract (v1) and of the additive routes the console uses.
// Mirrors backend/pierside/models/mission.py and plan.py; keep field names identical.

export type LonLat = [number, number];

export interface PayloadSpec {
  power_w: number;
  swath_m: number;
  altitude_m?: number | null;
}
export type Catalogue = Record<string, PayloadSpec>;

export interface Vehicle {
  id: string;
  depot: LonLat;
  position?: LonLat | null;
  speed_mps: number;
  battery_wh: number;
  move_w: number;
  payloads: string[];
  available?: boolean;
}

export interface PolygonGeometry {
  type: 'Polygon';
  coordinates: LonLat[][];
}

export interface SurveyTask {
  id: string;
  type: 'survey';
  payload: string;
  area: PolygonGeometry;
}

export interface SampleTask {
  id: string;
  type: 'sample';
  payload: string;
  point: LonLat;
  duration_s?: number | null;
}

export type Task = SurveyTask | SampleTask;

export interface Settings {
  communicate_s: number;
  sample_s: number;
}

export interface Mission {
  name: string;
  payloads?: Catalogue | null;
  vehicles: Vehicle[];
  tasks: Task[];
  settings?: Settings;
}

export interface StoredMission {
  id: string;
  mission: Mission;
  created_at?: string;
  updated_at?: string;
}

export interface MissionSummary {
  id: string;
  name: string;
  created_at?: string;
  updated_at?: string;
  [extra: string]: unknown;
}

export type PlanStatus = 'solved' | 'unsolvable' | 'timeout' | 'error';
export type ActionName = 'move' | 'survey' | 'sample' | 'communicate';

export interface PlanStep {
  vehicle: string;
  action: ActionName;
  task: string | null;
  from: string;
  to: string;
  start_s: number;
  duration_s: number;
  energy_wh: number;
  path?: LonLat[] | null;
}

export type IssueKind =
  | 'no_vehicle_with_payload'
  | 'not_enough_energy'
  | 'vehicle_unavailable'
  | 'shared_start'
  | 'too_large_for_engine'
  | 'jointly_infeasible'
  | 'engine_failure'
  | 'no_plan_found'
  | string;

export interface DiagnosisIssue {
  kind: IssueKind;
  task?: string | null;
  vehicle?: string | null;
  message: string;
  need_wh?: number | null;
  have_wh?: number | null;
}

export type RelaxationKind = 'drop_task' | 'change_payload' | 'raise_battery' | 'enable_vehicle' | 'add_payload';

export interface Relaxation {
  kind: RelaxationKind | string;
  task?: string | null;
  vehicle?: string | null;
  payload?: string | null;
  battery_wh?: number | null;
  message: string;
  verified?: boolean;
}

export interface Diagnosis {
  summary: string;
  issues: DiagnosisIssue[];
  relaxations: Relaxation[];
  infeasible_tasks: string[];
}

export interface CheckReport {
  valid: boolean;
  problems: string[];
}

export interface PlanDocument {
  id: string;
  mission_id: string;
  status: PlanStatus;
  engine: string;
  makespan_s: number | null;
  solve_time_s: number;
  locations: Record<string, LonLat>;
  steps: PlanStep[];
  diagnosis: Diagnosis | null;
  message?: string | null;
  lower_bound_s?: number | null;
  first_plan_s?: number | null;
  created_at?: string | null;
  check?: CheckReport | null;
  improvements?: { t_s: number; makespan_s: number }[];
}

export interface PlanSummary {
  id: string;
  status: PlanStatus;
  engine: string;
  makespan_s: number | null;
  created_at?: string | null;
  lower_bound_s?: number | null;
  solve_time_s?: number | null;
  [extra: string]: unknown;
}

export interface EngineInfo {
  name: string;
  available: boolean;
  description?: string;
}

export interface EngineList {
  engines: EngineInfo[];
  auto: string | null;
}

export interface CoverageRequest {
  area: PolygonGeometry;
  payload: string;
  speed_mps: number;
  payloads?: Catalogue;
}

export interface CoverageResult {
  area_m2: number;
  path_length_m: number;
  spacing_m: number;
  lines: number;
  duration_s: number;
  path: LonLat[];
}

export interface PddlTexts {
  domain: string;
  problem: string;
  plan: string;
}

export type Role = 'operator' | 'observer' | 'anonymous';

export type SeaState = 'calm' | 'realistic' | 'rough';

export interface DispatchRequest {
  time_scale: number;
  seed: number;
  sea: SeaState;
  /** additive (this backend): alert when a vehicle's predicted delay passes this, s */
  alert_delay_s?: number;
}

export interface VehicleState {
  position: LonLat;
  depth_m?: number | null;
  battery_wh?: number | null;
  action?: string | null;
  task?: string | null;
  heading_deg?: number | null;
}

export interface DiscrepancyRow {
  vehicle: string;
  action: string;
  count: number;
  mean_s: number;
  std_s: number;
}

export type ExecutionStatus = 'running' | 'done' | 'aborted' | string;

/** A replan proposal the execution manager attaches to a drift alert: a stored, solved plan of a
 * stored mission, planned from the fleet's state at `at_s` and not switched to. The plan's times
 * count from `at_s`; `predicted_end_s` and `current_predicted_end_s` are execution (sim) times. */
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

export interface ExecutionDoc {
  id: string;
  plan_id: string;
  status: ExecutionStatus;
  sim_time_s: number;
  vehicles: Record<string, VehicleState>;
  discrepancy: DiscrepancyRow[];
  delivered_tasks?: string[];
  proposal?: ReplanProposal | null;
  [extra: string]: unknown;
}

export interface ExecutionEvent {
  type?: 'event';
  vehicle: string;
  action: string;
  task?: string | null;
  /** contract name; this backend also sends `kind` (start | end | abandoned) */
  phase?: 'start' | 'end';
  kind?: 'start' | 'end' | 'abandoned' | string;
  planned_start_s?: number | null;
  planned_end_s?: number | null;
  actual_s: number;
  actual_start_s?: number | null;
  plan_id?: string | null;
  step?: number;
  seq?: number;
}

export interface ExecutionSummary {
  id: string;
  plan_id: string;
  status: string;
  sim_time_s?: number | null;
  created_at?: string;
  updated_at?: string;
}

export interface Evaluation {
  plan_id: string;
  runs: number;
  sea: string;
  planned_makespan_s: number;
  p50_makespan_s: number;
  p90_makespan_s: number;
  deadline_s: number;
  p_all_delivered: number;
  p_all_delivered_before_deadline: number;
  [extra: string]: unknown;
}

export interface ReplanRequest {
  engine: string;
  time_limit_s: number;
  tasks?: Task[];
}

export type ExecutionMessage =
  | { type: 'state'; sim_time_s: number; vehicles: Record<string, VehicleState>; plan_id?: string; status?: ExecutionStatus; replanning?: boolean; predicted_delay_s?: number | null }
  | ({ type: 'event' } & ExecutionEvent)
  | { type: 'alert'; message: string; predicted_delay_s?: number | null; vehicle?: string | null; sim_time_s?: number; threshold_s?: number }
  | { type: 'done'; status: ExecutionStatus; discrepancy?: DiscrepancyRow[]; delivered_tasks?: string[]; message?: string | null; sim_time_s?: number }
  | { type: 'replanned' | 'replan_failed'; plan_id: string; mission_id?: string; at_s?: number; status?: string; message?: string | null }
  | { type: 'plan'; plan_id: string; [k: string]: unknown }
  | ({ type: 'proposal'; execution_id?: string; seq?: number } & ReplanProposal);

export type ProgressMessage =
  | { type: 'started'; plan_id: string; engine: string; time_limit_s?: number }
  | { type: 'progress'; plan_id?: string; engine: string; t_s: number; makespan_s: number }
  | { type: 'done'; plan_id: string; status?: PlanStatus; makespan_s?: number | null }
  | { type: 'error'; message: string };

export interface ValidationDetail {
  loc: (string | number)[];
  msg: string;
  type?: string;
}
