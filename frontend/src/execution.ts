// Dispatch and watch: POST an execution, follow it on its WebSocket (state, event, alert, done),
// poll its discrepancy table, abort, and replan from the fleet's state (phase-2 contacts).
import { ApiError, api, wsUrl } from './api/client';
import type { DispatchRequest, ExecutionDoc, ExecutionEvent, ExecutionMessage, Mission, PlanDocument, Task } from './api/types';
import { currentToken, tokenRejected } from './auth';
import { parseProposal } from './lib/proposal';
import { showPlan } from './planning';
import { type Alert, type ExecState, store } from './state';
import { reportError, toast } from './ui';

const KEY = 'pierside.execution';
let ws: WebSocket | null = null;
let pollTimer: number | null = null;
let reconnectTimer: number | null = null;
let reconnectDelay = 1000;
let alerted = new Set<string>();

/** Client-side drift threshold, seconds: an action ending later (or earlier) than this raises an alert. */
export const driftSettings = { threshold_s: 120 };

function newExec(id: string, planId: string): ExecState {
  return { id, planId, status: 'running', simTime: 0, vehicles: {}, events: [], discrepancy: [], alerts: [], planStart: { [planId]: 0 }, delivered: new Set(), connected: false, proposal: null };
}

export async function dispatch(req: DispatchRequest): Promise<void> {
  const plan = store.plan;
  if (!plan || plan.status !== 'solved') return void toast('Dispatch needs a solved plan.', 'warn');
  if (store.readOnly) return void toast('Read-only: log in with the operator token to dispatch.', 'warn');
  if (store.exec && store.exec.status === 'running') return void toast('An execution is already running: abort it first.', 'warn');
  try {
    const r = await api.dispatch(plan.id, { ...req, alert_delay_s: driftSettings.threshold_s });
    const exec = newExec(r.id, plan.id);
    alerted = new Set();
    try {
      localStorage.setItem(KEY, r.id);
    } catch {
      /* ignore */
    }
    store.setExec(exec);
    connect(exec);
    startPolling(exec);
    toast(`Dispatched plan ${plan.id} (execution ${r.id}, ×${req.time_scale}, ${req.sea} sea).`, 'ok');
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) tokenRejected();
    reportError(e, 'Dispatching');
  }
}

/** Re-attaches to an execution (after a reload, or from its id). */
export async function watch(id: string): Promise<boolean> {
  try {
    const doc = await api.getExecution(id);
    const exec = newExec(doc.id ?? id, doc.plan_id);
    applyDoc(exec, doc);
    try {
      const evs = await api.executionEvents(id);
      if (Array.isArray(evs))
        for (const ev of evs) {
          const t = ev.type ?? 'event';
          if (t === 'event') onEvent(exec, ev, false);
          else if (t === 'alert') {
            const a = ev as unknown as { message: string; predicted_delay_s?: number; vehicle?: string; sim_time_s?: number };
            exec.alerts.unshift({ at_s: a.sim_time_s ?? 0, message: a.message, delay_s: a.predicted_delay_s ?? null, source: 'server', vehicle: a.vehicle ?? null });
          } else if (t === 'replanned') {
            const r = ev as unknown as { plan_id: string; at_s?: number };
            if (r.plan_id) exec.planStart[r.plan_id] = r.at_s ?? 0;
          }
        }
    } catch {
      /* the events route is optional */
    }
    if (!store.plan || store.plan.id !== doc.plan_id) await showPlan(doc.plan_id);
    store.setExec(exec);
    store.events.emit('execTick', exec);
    for (const ev of exec.events) store.events.emit('execEvent', { exec, event: ev });
    if (exec.status === 'running') {
      connect(exec);
      startPolling(exec);
    }
    return true;
  } catch (e) {
    if (!(e instanceof ApiError && e.status === 404)) reportError(e, 'Re-attaching to the execution');
    return false;
  }
}

export async function resumeStored(): Promise<void> {
  let id: string | null = null;
  try {
    id = localStorage.getItem(KEY);
  } catch {
    return;
  }
  if (!id) return;
  const ok = await watch(id);
  if (!ok) {
    try {
      localStorage.removeItem(KEY);
    } catch {
      /* ignore */
    }
  }
}

function applyDoc(exec: ExecState, doc: ExecutionDoc): void {
  exec.status = doc.status ?? exec.status;
  if (Number.isFinite(doc.sim_time_s)) exec.simTime = Math.max(exec.simTime, doc.sim_time_s);
  if (doc.vehicles && Object.keys(doc.vehicles).length) exec.vehicles = doc.vehicles;
  if (Array.isArray(doc.discrepancy)) exec.discrepancy = doc.discrepancy;
  const delivered = doc.delivered_tasks;
  if (Array.isArray(delivered)) for (const t of delivered) exec.delivered.add(String(t));
  if (doc.plan_id) switchedTo(exec, doc.plan_id, exec.simTime);
  if ('proposal' in doc) setProposal(exec, parseProposal(doc.proposal));
}

/** Records the server's latest replan proposal; tells the panel when it changed. */
function setProposal(exec: ExecState, p: ExecState['proposal']): void {
  // the server keeps the latest; a document without one says nothing new
  if (!p || exec.proposal?.plan_id === p.plan_id) return;
  const wasShown = !!exec.proposal && store.comparePlan?.id === exec.proposal.plan_id;
  exec.proposal = p;
  store.events.emit('proposal', { exec, proposal: p });
  // the operator was looking at the previous proposal: show the new one in its place
  if (wasShown && store.exec === exec) void showProposal({ quiet: true });
}

/** Shows a proposal as the compared plan: routes faint on the map, bars on the timeline from at_s. */
export async function showProposal(opts: { quiet?: boolean } = {}): Promise<boolean> {
  const exec = store.exec;
  const p = exec?.proposal;
  if (!exec || !p) return false;
  // the proposal's times count from at_s: place it there on this execution's timeline
  exec.planStart[p.plan_id] = p.at_s;
  const plan = await showPlan(p.plan_id, { compare: true });
  if (!plan) return false;
  if (store.exec !== exec) return false;
  // a newer proposal came in while this one loaded: show that one instead
  if (exec.proposal && exec.proposal.plan_id !== p.plan_id) return showProposal(opts);
  if (!opts.quiet) toast(`Showing the replan proposal (plan ${p.plan_id}) as the compared plan, from ${Math.round(p.at_s)} s.`, 'info', 3000);
  return true;
}

export function hideProposal(): void {
  const p = store.exec?.proposal;
  if (p && store.comparePlan?.id === p.plan_id) store.setCompare(null);
}

/** The execution now follows `planId` (a replan, ours or another console's): show that plan. */
function switchedTo(exec: ExecState, planId: string, at: number): void {
  if (planId === exec.planId) return;
  if (!(planId in exec.planStart)) exec.planStart[planId] = at;
  exec.planId = planId;
  if (store.plan?.id !== planId && store.exec === exec) {
    void (async () => {
      const p = await showPlan(planId);
      if (p && store.missionId !== p.mission_id) {
        try {
          const sm = await api.getMission(p.mission_id);
          if (store.plan?.id === planId) store.setMission(sm.mission, p.mission_id, { saved: true, reason: 'replan' });
        } catch {
          /* keep the editor as it is */
        }
      }
    })();
  }
  store.events.emit('exec', exec);
}

function connect(exec: ExecState): void {
  closeSocket();
  let sock: WebSocket;
  try {
    sock = new WebSocket(wsUrl(`ws/executions/${encodeURIComponent(exec.id)}`, currentToken()));
  } catch (e) {
    reportError(e, 'Opening the execution stream');
    return;
  }
  ws = sock;
  sock.onopen = () => {
    exec.connected = true;
    reconnectDelay = 1000;
    store.events.emit('exec', exec);
  };
  sock.onmessage = (ev) => {
    let msg: ExecutionMessage;
    try {
      msg = JSON.parse(String(ev.data)) as ExecutionMessage;
    } catch {
      return;
    }
    if (store.exec !== exec) return;
    handle(exec, msg);
  };
  sock.onclose = () => {
    if (ws === sock) ws = null;
    exec.connected = false;
    if (store.exec === exec) store.events.emit('exec', exec);
    if (store.exec === exec && exec.status === 'running') {
      reconnectTimer = window.setTimeout(() => {
        reconnectTimer = null;
        if (store.exec === exec && exec.status === 'running') connect(exec);
      }, reconnectDelay);
      reconnectDelay = Math.min(reconnectDelay * 2, 15000);
    }
  };
}

function closeSocket(): void {
  if (reconnectTimer) window.clearTimeout(reconnectTimer);
  reconnectTimer = null;
  if (ws) {
    const w = ws;
    ws = null;
    w.onclose = null;
    w.close();
  }
}

function startPolling(exec: ExecState): void {
  if (pollTimer) window.clearInterval(pollTimer);
  const tick = async () => {
    if (store.exec !== exec) return;
    try {
      const doc = await api.getExecution(exec.id);
      const wasRunning = exec.status === 'running';
      applyDoc(exec, doc);
      if (!exec.connected) store.events.emit('execTick', exec);
      store.events.emit('exec', exec);
      if (wasRunning && exec.status !== 'running') finish(exec, exec.status);
    } catch {
      /* transient */
    }
  };
  pollTimer = window.setInterval(tick, 4000);
  void tick();
}

function stopPolling(): void {
  if (pollTimer) window.clearInterval(pollTimer);
  pollTimer = null;
}

function handle(exec: ExecState, msg: ExecutionMessage): void {
  switch (msg.type) {
    case 'state':
      if (Number.isFinite(msg.sim_time_s)) exec.simTime = msg.sim_time_s;
      if (msg.vehicles) exec.vehicles = msg.vehicles;
      if (msg.plan_id) switchedTo(exec, msg.plan_id, exec.simTime);
      store.events.emit('execTick', exec);
      break;
    case 'event':
      onEvent(exec, msg, true);
      break;
    case 'alert': {
      const a: Alert = { at_s: msg.sim_time_s ?? exec.simTime, message: msg.message, delay_s: msg.predicted_delay_s ?? null, source: 'server', vehicle: msg.vehicle ?? null };
      exec.alerts.unshift(a);
      store.events.emit('alert', a);
      store.events.emit('exec', exec);
      break;
    }
    case 'done':
      if (Array.isArray(msg.discrepancy)) exec.discrepancy = msg.discrepancy;
      if (Array.isArray(msg.delivered_tasks)) for (const t of msg.delivered_tasks) exec.delivered.add(t);
      if (msg.message) toast(msg.message, 'info', 6000);
      finish(exec, msg.status ?? 'done');
      break;
    case 'replanned':
      if (msg.plan_id) {
        exec.planStart[msg.plan_id] = msg.at_s ?? exec.simTime;
        switchedTo(exec, msg.plan_id, msg.at_s ?? exec.simTime);
      }
      break;
    case 'replan_failed':
      toast(`Replan gave no new plan (${msg.status ?? 'failed'}): ${msg.message ?? 'the old plan goes on'}.`, 'warn', 7000);
      break;
    case 'proposal':
      setProposal(exec, parseProposal(msg));
      break;
    case 'plan':
      if (msg.plan_id && !(msg.plan_id in exec.planStart)) {
        exec.planStart[msg.plan_id] = exec.simTime;
        exec.planId = msg.plan_id;
        store.events.emit('exec', exec);
      }
      break;
    default:
      break;
  }
}

function onEvent(exec: ExecState, raw: ExecutionEvent, live: boolean): void {
  const ev: ExecutionEvent = { ...raw, phase: raw.phase ?? (raw.kind === 'start' ? 'start' : 'end') };
  exec.events.push(ev);
  if (ev.phase === 'end' && ev.action === 'communicate' && ev.task) exec.delivered.add(ev.task);
  if (live) store.events.emit('execEvent', { exec, event: ev });
  // client-side drift alert (an action cut short by a replan or an abort is no drift)
  if (ev.kind === 'abandoned') return;
  const planned = ev.phase === 'end' ? ev.planned_end_s : ev.planned_start_s;
  if (planned == null) return;
  const drift = ev.actual_s - planned;
  if (Math.abs(drift) <= driftSettings.threshold_s) return;
  const key = `${ev.vehicle}|${ev.action}|${ev.task ?? ''}|${ev.phase}|${Math.round(planned)}`;
  if (alerted.has(key)) return;
  alerted.add(key);
  const a: Alert = {
    at_s: ev.actual_s,
    message: `${ev.vehicle}: ${ev.action}${ev.task ? ` ${ev.task}` : ''} ${ev.phase === 'end' ? 'ended' : 'started'} ${Math.abs(Math.round(drift))} s ${drift > 0 ? 'late' : 'early'} (threshold ${driftSettings.threshold_s} s)`,
    delay_s: drift,
    source: 'client',
    vehicle: ev.vehicle,
  };
  exec.alerts.unshift(a);
  if (live) {
    store.events.emit('alert', a);
    store.events.emit('exec', exec);
  }
}

function finish(exec: ExecState, status: string): void {
  exec.status = status;
  closeSocket();
  stopPolling();
  void (async () => {
    try {
      applyDoc(exec, await api.getExecution(exec.id));
    } catch {
      /* keep what we have */
    }
    exec.status = status === 'running' ? 'done' : status;
    store.events.emit('exec', exec);
  })();
  store.events.emit('exec', exec);
  toast(`Execution ${exec.id} ${status}.`, status === 'done' ? 'ok' : 'warn');
}

export async function abort(): Promise<void> {
  const exec = store.exec;
  if (!exec || exec.status !== 'running') return;
  try {
    const doc = await api.abort(exec.id);
    if (doc && typeof doc === 'object' && 'status' in doc) applyDoc(exec, doc as ExecutionDoc);
    finish(exec, 'aborted');
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) tokenRejected();
    reportError(e, 'Aborting');
  }
}

/** Stops watching (the execution itself goes on on the server if still running). */
export function detach(): void {
  closeSocket();
  stopPolling();
  try {
    localStorage.removeItem(KEY);
  } catch {
    /* ignore */
  }
  store.setExec(null);
}

/** The executing plan's mission: the tasks it still has to deliver, and the new ones drawn since. */
export function replanTasks(): { remaining: Task[]; added: Task[]; delivered: string[] } {
  const exec = store.exec;
  const planMission: Mission | null = store.planMission;
  const editing = store.mission;
  const delivered = exec ? [...exec.delivered] : [];
  const baseIds = new Set((planMission?.tasks ?? []).map((t) => t.id));
  const source = store.missionId === store.plan?.mission_id ? editing.tasks : planMission?.tasks ?? editing.tasks;
  const remaining = source.filter((t) => baseIds.has(t.id) && !exec?.delivered.has(t.id));
  const added = source.filter((t) => !baseIds.has(t.id));
  return { remaining, added, delivered };
}

export async function replan(engine: string, timeLimitS: number): Promise<PlanDocument | null> {
  const exec = store.exec;
  if (!exec) return null;
  if (store.readOnly) {
    toast('Read-only: log in with the operator token to replan.', 'warn');
    return null;
  }
  const { remaining, added } = replanTasks();
  const tasks = [...remaining, ...added];
  store.events.emit('busy', { what: 'replan', on: true });
  try {
    const plan = await api.replan(exec.id, { engine, time_limit_s: timeLimitS, tasks });
    if (!(plan.id in exec.planStart)) exec.planStart[plan.id] = exec.simTime;
    if (plan.status === 'solved') {
      exec.planId = plan.id;
      if (exec.status !== 'running') {
        // the server resumes a finished or aborted execution on the new plan
        exec.status = 'running';
        connect(exec);
        startPolling(exec);
      }
    }
    try {
      const sm = await api.getMission(plan.mission_id);
      store.setMission(sm.mission, plan.mission_id, { saved: true, reason: 'replan', keepUndo: false });
      store.setPlan(plan, sm.mission);
    } catch {
      await showPlan(plan);
    }
    store.events.emit('exec', exec);
    toast(
      plan.status === 'solved'
        ? `Replanned: plan ${plan.id} (new mission ${plan.mission_id}), ${tasks.length} task(s), makespan ${Math.round(plan.makespan_s ?? 0)} s. The fleet continues on it.`
        : `Replan ${plan.status}: ${plan.diagnosis?.summary ?? plan.message ?? ''}`,
      plan.status === 'solved' ? 'ok' : 'warn',
      7000,
    );
    return plan;
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) tokenRejected();
    reportError(e, 'Replanning');
    return null;
  } finally {
    store.events.emit('busy', { what: 'replan', on: false });
  }
}
