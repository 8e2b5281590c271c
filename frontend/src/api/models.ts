// The console's names for the server's models. Every wire type here is an alias of the types
// generated from the server's OpenAPI document (schema.d.ts, `make api-types`): nothing is
// mirrored by hand. The few console-only types (Role, LonLat, the WebSocket messages in
// messages.ts) say so.
import type { components, operations } from './schema';

type S = components['schemas'];

/** The generated types are the models' input schemas: a field with a default is optional there.
 * The server's answers are dumped with every default filled, so for what the console reads
 * `Filled` makes those fields required (no guess: they are the same fields, made present). */
type Filled<T, K extends keyof T> = Omit<T, K> & { [P in K]-?: Exclude<T[P], undefined> };

export type LonLat = [number, number];

export type PayloadSpec = S['PayloadSpec'];
export type Catalogue = Record<string, PayloadSpec>;
export type PolygonGeometry = S['PolygonGeometry'];
export type MultiPolygonGeometry = S['MultiPolygonGeometry'];
export type SurveyTask = S['SurveyTask'];
export type SampleTask = S['SampleTask'];
export type Task = SurveyTask | SampleTask;
export type Settings = S['Settings'];
/** The server fills `payloads` (default []) in every vehicle it stores; the editor relies on it. */
export type Vehicle = S['Vehicle'] & { payloads: string[] };
/** A mission as the editor holds it: `tasks` always there (the server's default is []). */
export type Mission = Omit<S['Mission'], 'tasks' | 'vehicles'> & { tasks: Task[]; vehicles: Vehicle[] };
export type StoredMission = Omit<S['MissionOut'], 'mission'> & { mission: Mission };
export type MissionSummary = S['MissionSummary'];

export type Diagnosis = Filled<S['Diagnosis'], 'issues' | 'relaxations' | 'infeasible_tasks'>;
export type CheckReport = Filled<S['CheckReport'], 'problems'>;
export type PlanDocument = Omit<Filled<S['PlanDocument'], 'steps' | 'locations'>, 'diagnosis' | 'check'> & {
  diagnosis?: Diagnosis | null;
  check?: CheckReport | null;
};
export type PlanStatus = PlanDocument['status'];
export type PlanStep = S['PlanStep'];
/** GET /api/plans/{id} while it is being solved (202) */
export type Solving = S['Solving'];
export type PlanSummary = S['PlanSummary'];
export type DiagnosisIssue = S['DiagnosisIssue'];
export type Relaxation = S['Relaxation'];
export type PddlTexts = S['PddlTexts'];
export type EngineInfo = S['EngineOut'];
export type EngineList = S['EnginesOut'];
export type CoverageRequest = S['CoverageIn'];
export type CoverageResult = S['CoverageOut'];
export type Health = S['HealthOut'];
export type WhoAmI = S['WhoAmI'];
export type ValidationDetail = S['ValidationError'];

// the chart (contract v1.2): keep-out areas and depth in the mission, and the chart tools' answers
export type KeepOutArea = S['KeepOutArea'];
export type Depth = S['Depth'];
export type Sounding = NonNullable<Depth['soundings']>[number];
export type ChartRequest = S['ChartIn'];
export type ChartView = S['ChartOut'];
export type DepthBand = S['DepthBand'];
export type ChartWarning = S['ChartWarning'];
export type DepthRequest = S['DepthIn'];
export type DepthAnswer = S['DepthOut'];
export type DepthImport = S['DepthImportOut'];
export type DepthFormat = NonNullable<operations['import_depth_api_tools_import_depth_post']['parameters']['query']>['format'];
export type KeepOutImport = S['KeepOutImportOut'];

export type DispatchRequest = Partial<S['ExecutionRequest']>;
export type SeaState = S['ExecutionRequest']['sea'];
export type ReplanRequest = Partial<S['ReplanRequest']>;
export type ReplanPreviewRequest = Partial<S['ReplanPreviewRequest']>;
export type ReplanPreview = S['ReplanPreview'];
export type ReplanAssignment = S['ReplanAssignment'];
export type ExecutionView = S['ExecutionView'];
export type ExecutionStatus = ExecutionView['status'];
export type ExecutionSummary = S['ExecutionSummary'];
export type VehicleState = S['VehicleView'];
export type DiscrepancyRow = S['DiscrepancyRow'];
export type Evaluation = S['Evaluation'];

/** Console-only: who the token says the user is (WhoAmI.role, or no token at all). */
export type Role = 'operator' | 'observer' | 'anonymous';
