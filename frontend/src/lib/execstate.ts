// The watched execution's state and the one function that changes it: every message the server
// sends (live on the WebSocket, or stored and read back) goes through `applyMessage`, which
// returns a new state and the effects the console must show (toasts, alerts, a plan switch).
// Pure: no DOM, no store, so every server message type can be checked in a unit test.
import type { ExecutionMessage, ReplanProposal, StepEvent, VehicleMessage } from '../api/messages';
import type { DiscrepancyRow, ExecutionView, VehicleState } from '../api/models';

export interface Alert {
  at_s: number;
  message: string;
  delay_s: number | null;
  /** server: the server's drift prediction; client: this console's drift threshold; vehicle: a real vehicle's link */
  source: 'server' | 'client' | 'vehicle';
  vehicle: string | null;
}

/** sim: the simulated fleet; imc: real vehicles, each plan vehicle bound to an IMC system */
export type FleetKind = 'sim' | 'imc';

export interface ExecState {
  readonly id: string;
  readonly fleet: FleetKind;
  readonly planId: string;
  readonly status: string;
  readonly simTime: number;
  readonly vehicles: Readonly<Record<string, VehicleState>>;
  readonly events: readonly StepEvent[];
  readonly discrepancy: readonly DiscrepancyRow[];
  readonly alerts: readonly Alert[];
  /** sim time at which each plan of this execution started (the first at 0, replans later) */
  readonly planStart: Readonly<Record<string, number>>;
  /** tasks whose data were delivered (communicate ended) */
  readonly delivered: readonly string[];
  readonly connected: boolean;
  /** the server's latest replan proposal (attached to a drift alert), not switched to */
  readonly proposal: ReplanProposal | null;
  /** what the real vehicles' links said, newest first */
  readonly notices: readonly VehicleMessage[];
  /** client drift alerts already raised (vehicle|action|task|kind|planned), so each is raised once */
  readonly alerted: readonly string[];
  /** vehicles the operator stopped or aborted, whose part failed, or sent home: no work by default */
  readonly stopped: readonly string[];
  /** stops not acknowledged (yet) by the vehicle: vehicle -> the server's words */
  readonly stopping: Readonly<Record<string, string>>;
  /** data on board, not delivered: vehicle -> tasks */
  readonly held: Readonly<Record<string, readonly string[]>>;
  /** the execution's tasks not delivered (all of them, not only the current plan's) */
  readonly tasksLeft: readonly string[];
  /** a vehicle whose part failed -> why, in its words */
  readonly failures: Readonly<Record<string, string>>;
}

export type ToastKind = 'info' | 'ok' | 'warn' | 'error';

export type Effect =
  | { kind: 'toast'; text: string; level: ToastKind; ms?: number }
  | { kind: 'alert'; alert: Alert }
  | { kind: 'event'; event: StepEvent }
  | { kind: 'proposal'; proposal: ReplanProposal }
  | { kind: 'switched'; planId: string }
  | { kind: 'finished'; status: string };

export interface Applied {
  exec: ExecState;
  effects: Effect[];
  /** false only for a message type this console does not know (never for the server's own) */
  known: boolean;
}

export function newExec(id: string, planId: string, fleet: FleetKind = 'sim'): ExecState {
  return {
    id, fleet, planId, status: 'running', simTime: 0, vehicles: {}, events: [], discrepancy: [], alerts: [], planStart: { [planId]: 0 },
    delivered: [], connected: false, proposal: null, notices: [], alerted: [], stopped: [], stopping: {}, held: {},
    tasksLeft: [], failures: {},
  };
}

/** The execution now follows `planId` (a replan, ours or another console's). */
function switchTo(exec: ExecState, planId: string, at: number, effects: Effect[]): ExecState {
  if (planId === exec.planId) return exec;
  effects.push({ kind: 'switched', planId });
  return { ...exec, planId, planStart: planId in exec.planStart ? exec.planStart : { ...exec.planStart, [planId]: at } };
}

function withProposal(exec: ExecState, p: ReplanProposal | null, effects: Effect[]): ExecState {
  // the server keeps the latest; one already known says nothing new
  if (!p || exec.proposal?.plan_id === p.plan_id) return exec;
  effects.push({ kind: 'proposal', proposal: p });
  return { ...exec, proposal: p };
}

function addAlert(exec: ExecState, a: Alert, effects: Effect[]): ExecState {
  effects.push({ kind: 'alert', alert: a });
  return { ...exec, alerts: [a, ...exec.alerts].slice(0, 200) };
}

function union(a: readonly string[], b: readonly string[] | null | undefined): readonly string[] {
  if (!b || !b.length) return a;
  const s = new Set(a);
  for (const x of b) s.add(String(x));
  return s.size === a.length ? a : [...s];
}

function onStep(exec: ExecState, ev: StepEvent, thresholdS: number, effects: Effect[]): ExecState {
  let next: ExecState = { ...exec, events: [...exec.events, ev] };
  if (ev.kind === 'end' && ev.action === 'communicate' && ev.task) next = { ...next, delivered: union(next.delivered, [ev.task]) };
  effects.push({ kind: 'event', event: ev });
  // client-side drift alert (an action cut short by a replan or an abort is no drift)
  if (ev.kind === 'abandoned') return next;
  const planned = ev.kind === 'end' ? ev.planned_end_s : ev.planned_start_s;
  if (planned === null) return next; // a step with no planned time has no drift to measure
  const drift = ev.actual_s - planned;
  if (!Number.isFinite(drift) || Math.abs(drift) <= thresholdS) return next;
  const key = `${ev.vehicle}|${ev.action}|${ev.task ?? ''}|${ev.kind}|${Math.round(planned)}`;
  if (next.alerted.includes(key)) return next;
  next = { ...next, alerted: [...next.alerted, key] };
  return addAlert(next, {
    at_s: ev.actual_s,
    message: `${ev.vehicle}: ${ev.action}${ev.task ? ` ${ev.task}` : ''} ${ev.kind === 'end' ? 'ended' : 'started'} ${Math.abs(Math.round(drift))} s ${drift > 0 ? 'late' : 'early'} (threshold ${thresholdS} s)`,
    delay_s: drift,
    source: 'client',
    vehicle: ev.vehicle,
  }, effects);
}

const NOTICE_LEVEL: Record<VehicleMessage['kind'], ToastKind> = {
  dispatched: 'ok',
  dispatch_failed: 'error',
  plan_completed: 'ok',
  plan_failed: 'error',
  vehicle_error: 'error',
  contact_lost: 'warn',
  contact_regained: 'info',
  entity_missing: 'warn',
  onboard: 'info',
};

/** A message this console was not built for: the `never` makes a new server type a type error. */
function unknownMessage(msg: never): Applied['known'] {
  console.warn('execution stream: unknown message', msg);
  return false;
}

/** Applies one server message to the execution's state. */
export function applyMessage(exec: ExecState, msg: ExecutionMessage, thresholdS: number): Applied {
  const effects: Effect[] = [];
  let next = exec;
  switch (msg.type) {
    case 'state':
      next = { ...exec, simTime: Number.isFinite(msg.sim_time_s) ? msg.sim_time_s : exec.simTime, vehicles: msg.vehicles ?? exec.vehicles };
      if (msg.progress) next = { ...next, tasksLeft: msg.progress.tasks_left };
      if (msg.plan_id) next = switchTo(next, msg.plan_id, next.simTime, effects);
      break;
    case 'event':
      switch (msg.kind) {
        case 'start':
        case 'end':
        case 'abandoned':
          next = onStep(exec, { ...msg, kind: msg.kind }, thresholdS, effects);
          break;
        case 'battery_empty':
          next = addAlert(exec, { at_s: msg.actual_s, message: `${msg.vehicle}: battery empty, it stops where it is`, delay_s: null, source: 'server', vehicle: msg.vehicle }, effects);
          break;
        case 'replanned': {
          // the server sets the new plan and its start on a replan event (models/execution.py)
          if (msg.plan_id === null || msg.at_s === null) return { exec, effects, known: true };
          const at = msg.at_s;
          next = switchTo({ ...exec, planStart: { ...exec.planStart, [msg.plan_id]: at } }, msg.plan_id, at, effects);
          effects.push({ kind: 'toast', text: `Replanned at ${Math.round(at)} s: plan ${msg.plan_id} (new mission ${msg.mission_id}), ${msg.tasks} task(s), makespan ${Math.round(msg.makespan_s ?? 0)} s. The fleet continues on it.`, level: 'ok', ms: 7000 });
          break;
        }
        case 'replan_failed':
          effects.push({ kind: 'toast', text: `Replan gave no new plan (${msg.status}): ${msg.message}.`, level: 'warn', ms: 7000 });
          break;
        case 'preflight':
          // the pre-flight check the execution went on (real vehicles), with who confirmed its warnings
          effects.push({ kind: 'toast', text: `Pre-flight: ${msg.message ?? 'checked'}`, level: 'ok', ms: 6000 });
          break;
        case 'stopped':
          next = { ...exec, stopped: union(exec.stopped, msg.vehicle ? [msg.vehicle] : null) };
          // the server's words say who stopped it and how ("stopped by the operator (PlanControl STOP)")
          next = addAlert(next, { at_s: msg.actual_s, message: `${msg.vehicle ?? 'a vehicle'}: ${msg.message?.startsWith('stopped') ? msg.message : `stopped by the operator${msg.message ? ` (${msg.message})` : ''}`}`, delay_s: null, source: 'server', vehicle: msg.vehicle }, effects);
          break;
        case 'emergency_abort':
          next = { ...exec, stopped: union(exec.stopped, msg.vehicle ? [msg.vehicle] : null) };
          next = addAlert(next, { at_s: msg.actual_s, message: `${msg.vehicle ?? 'a vehicle'}: EMERGENCY ABORT (stops and surfaces)${msg.message ? `: ${msg.message}` : ''}`, delay_s: null, source: 'server', vehicle: msg.vehicle }, effects);
          break;
        case 'home':
          // a stopped or failed vehicle sent its own plan to its depot (the others go on with theirs)
          next = { ...exec, stopped: union(exec.stopped, msg.vehicle ? [msg.vehicle] : null) };
          effects.push({ kind: 'toast', text: msg.message ?? `${msg.vehicle} sent home`, level: 'ok', ms: 7000 });
          break;
        default:
          // an event kind this console was not built for: a new server kind fails typecheck here
          return { exec, effects, known: unknownMessage(msg) };
      }
      break;
    case 'alert':
      next = addAlert(exec, { at_s: msg.sim_time_s ?? exec.simTime, message: msg.message, delay_s: msg.predicted_delay_s ?? null, source: 'server', vehicle: msg.vehicle ?? null }, effects);
      break;
    case 'proposal': {
      const { type: _t, execution_id: _e, seq: _s, ...p } = msg;
      next = withProposal(exec, p, effects);
      break;
    }
    case 'done':
      next = {
        ...exec,
        status: msg.status,
        simTime: Number.isFinite(msg.sim_time_s) ? Math.max(exec.simTime, msg.sim_time_s) : exec.simTime,
        discrepancy: msg.discrepancy ?? exec.discrepancy,
        delivered: union(exec.delivered, msg.delivered_tasks),
        tasksLeft: msg.tasks_left,
      };
      if (msg.message) effects.push({ kind: 'toast', text: msg.message, level: 'info', ms: 6000 });
      effects.push({ kind: 'finished', status: msg.status });
      break;
    case 'vehicle':
      next = { ...exec, notices: [msg, ...exec.notices].slice(0, 100) };
      if (msg.kind === 'plan_failed') next = { ...next, failures: { ...next.failures, [msg.vehicle]: msg.message }, stopped: union(next.stopped, [msg.vehicle]) };
      effects.push({ kind: 'toast', text: `${msg.vehicle} (${msg.system}): ${msg.message}`, level: NOTICE_LEVEL[msg.kind], ms: 6000 });
      if (NOTICE_LEVEL[msg.kind] !== 'ok' && NOTICE_LEVEL[msg.kind] !== 'info')
        next = addAlert(next, { at_s: exec.simTime, message: `${msg.vehicle} (${msg.system}): ${msg.message}`, delay_s: null, source: 'vehicle', vehicle: msg.vehicle }, effects);
      break;
    default:
      return { exec, effects, known: unknownMessage(msg) };
  }
  return { exec: next, effects, known: true };
}

/** The failed parts a document tells of, in the vehicles' words (their alerts at the failure). */
function failuresOf(doc: ExecutionView): Record<string, string> {
  const out: Record<string, string> = {};
  for (const [v, view] of Object.entries(doc.vehicles)) {
    if (view.status !== 'failed') continue;
    const said = doc.alerts.filter((a) => a.vehicle === v && a.threshold_s === 0).pop();
    out[v] = said ? said.message : 'its part failed';
  }
  return out;
}

/** Folds an execution document (GET /api/executions/{id}) into the state. */
export function applyView(exec: ExecState, doc: ExecutionView, effects: Effect[] = []): ExecState {
  let next: ExecState = {
    ...exec,
    // the server's execution document says which fleet runs it (a field beyond the schema's six)
    fleet: doc.fleet === 'imc' ? 'imc' : exec.fleet,
    status: doc.status,
    simTime: Number.isFinite(doc.sim_time_s) ? Math.max(exec.simTime, doc.sim_time_s) : exec.simTime,
    vehicles: Object.keys(doc.vehicles).length ? doc.vehicles : exec.vehicles,
    discrepancy: doc.discrepancy,
    delivered: union(exec.delivered, Array.isArray(doc.delivered_tasks) ? (doc.delivered_tasks as string[]) : null),
    stopped: doc.stopped,
    stopping: doc.stopping,
    held: doc.held_tasks,
    tasksLeft: doc.progress ? doc.progress.tasks_left : exec.tasksLeft,
    failures: { ...failuresOf(doc), ...exec.failures },
  };
  next = switchTo(next, doc.plan_id, next.simTime, effects);
  return withProposal(next, (doc.proposal as ReplanProposal | null | undefined) ?? null, effects);
}

