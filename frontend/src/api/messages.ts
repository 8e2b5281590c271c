// The console's names for the server's WebSocket messages and real-vehicle views. Every type here
// is generated from the server's OpenAPI document (schema.d.ts, `make api-types`): the messages
// are pydantic models of backend/pierside/models/execution.py, one discriminated union on `type`
// (`ExecutionMessage`, `PlanningMessage`), named schemas in /openapi.json. Nothing is mirrored by
// hand: a new message type or a renamed field on the server fails `npm run typecheck` once the
// types are regenerated (and tests/test_console_types.py fails until they are).
import type { components } from './schema';

type S = components['schemas'];

/** The fleet's state now: first on every connection, then a few times a second. */
export type StateMessage = S['StateMessage'];
/** A step started, ended or was abandoned; a replan switched (or not); a battery ran out. */
export type EventMessage = S['EventMessage'];
export type EventKind = EventMessage['kind'];
/** An event about one plan step (the fields of the step are set on these kinds). */
export type StepEvent = EventMessage & { kind: 'start' | 'end' | 'abandoned' };
/** A vehicle's predicted delay passed the execution's threshold. */
export type AlertMessage = S['AlertMessage'];
/** A replan proposal attached to a drift alert (stored, solved, not switched to). */
export type ReplanProposal = S['Proposal'];
export type ProposalMessage = S['ProposalMessage'];
/** The end of the execution (live, or at once when a finished one is watched). */
export type DoneMessage = S['DoneMessage'];
/** What a real vehicle's link said (IMC): dispatch answers, plan ends, errors, contact. */
export type VehicleMessage = S['VehicleMessage'];
export type VehicleNoticeKind = VehicleMessage['kind'];

/** Every message of ws/executions/{id}: the server's discriminated union on `type`. */
export type ExecutionMessage = S['ExecutionMessage'];
/** What GET /api/executions/{id}/events returns: everything published but `state`. */
export type StoredExecutionMessage = Exclude<ExecutionMessage, StateMessage>;

/** Planning progress (ws/missions/{id}/progress). */
export type ProgressMessage = S['PlanningMessage'];

/** A system heard on the IMC link (GET /api/systems, contract v1.1). */
export type SystemView = S['ImcSystem'];
export type SystemPlanState = S['ImcPlanState'];

/** Dispatch to the real fleet: each plan vehicle bound to a system. */
export type FleetDispatchRequest = Pick<S['ExecutionRequest'], 'fleet' | 'vehicles'> & Partial<Pick<S['ExecutionRequest'], 'time_scale' | 'confirm_warnings' | 'confirmed_by'>>;
export type PreflightReport = S['PreflightReport'];
