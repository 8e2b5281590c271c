// Dispatch and watch: POST an execution (the simulated fleet, or real vehicles over IMC), follow
// it on its WebSocket, poll its document, abort (all or some vehicles), and replan from the
// fleet's state (phase-2 contacts). The execution's state lives in the store; this module only
// talks to the server and carries out the effects the store's reducer asks for.
import { ApiError, api, wsUrl } from './api/client';
import type { ExecutionMessage } from './api/messages';
import type { DispatchRequest, ExecutionView, Mission, PlanDocument, ReplanPreview, Task } from './api/models';
import { currentToken, tokenRejected } from './auth';
import { type Effect, type FleetKind, applyMessage, applyView, newExec } from './lib/execstate';
import { showPlan } from './planning';
import { checkServer } from './server';
import { store } from './state';
import { reportError, toast } from './ui';

const KEY = 'pierside.execution';
let ws: WebSocket | null = null;
let pollTimer: number | null = null;
let reconnectTimer: number | null = null;
let reconnectDelay = 1000;


function remember(id: string | null): void {
  try {
    if (id) localStorage.setItem(KEY, id);
    else localStorage.removeItem(KEY);
  } catch {
    /* private mode */
  }
}

/** Starts following a just-created execution. */
function follow(doc: ExecutionView, fleet: FleetKind): void {
  const exec = applyView(newExec(doc.id, doc.plan_id, fleet), doc);
  remember(doc.id);
  store.setExec(exec);
  connect(exec.id);
  startPolling(exec.id);
}

function preflight(what: string): PlanDocument | null {
  const plan = store.plan;
  if (!plan || plan.status !== 'solved') return void toast(`${what} needs a solved plan.`, 'warn'), null;
  if (store.readOnly) return void toast(`Read-only: log in with the operator token to ${what.toLowerCase()}.`, 'warn'), null;
  if (store.exec && store.exec.status === 'running') return void toast('An execution is already running: abort it first.', 'warn'), null;
  return plan;
}

/** Dispatch the shown plan to the simulated fleet. */
export async function dispatch(req: DispatchRequest): Promise<void> {
  const plan = preflight('Dispatch');
  if (!plan) return;
  try {
    const doc = await api.dispatch(plan.id, { ...req, alert_delay_s: store.driftThresholdS });
    follow(doc, 'sim');
    toast(`Dispatched plan ${plan.id} (execution ${doc.id}, ×${req.time_scale}, ${req.sea} sea).`, 'ok');
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) tokenRejected();
    reportError(e, 'Dispatching');
  }
}

/** Dispatch the shown plan to real vehicles: each plan vehicle to the system bound to it. The
 * server's refusal (409, 422) comes back as its own words for the operator to read and send again. */
export async function dispatchFleet(vehicles: Record<string, string>, confirmedBy: string | null): Promise<{ ok: true } | { ok: false; detail: string }> {
  const plan = preflight('Dispatch');
  if (!plan) return { ok: false, detail: 'not dispatched' };
  try {
    // the vehicles' own clocks time a real execution: no time_scale; warnings go only confirmed
    const body = confirmedBy ? { fleet: 'imc' as const, vehicles, confirm_warnings: true, confirmed_by: confirmedBy } : { fleet: 'imc' as const, vehicles };
    const doc = await api.dispatchFleet(plan.id, body);
    follow(doc, 'imc');
    toast(`Dispatched plan ${plan.id} to ${Object.entries(vehicles).map(([v, s]) => `${v} → ${s}`).join(', ')} (execution ${doc.id}).`, 'ok');
    return { ok: true };
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) tokenRejected();
    if (e instanceof ApiError && e.status > 0) return { ok: false, detail: e.detail };
    reportError(e, 'Dispatching to the vehicles');
    return { ok: false, detail: e instanceof Error ? e.message : String(e) };
  }
}

/** Re-attaches to an execution (after a reload, or from its id). */
export async function watch(id: string): Promise<boolean> {
  try {
    const doc = await api.getExecution(id);
    let exec = newExec(doc.id, doc.plan_id);
    try {
      // what happened so far, replayed quietly (its toasts were for the live watchers)
      for (const m of await api.executionEvents(id)) exec = applyMessage(exec, m, store.driftThresholdS).exec;
    } catch {
      /* the document alone still shows where the fleet is */
    }
    exec = applyView(exec, doc);
    if (!store.plan || store.plan.id !== exec.planId) await showPlan(exec.planId);
    remember(exec.id);
    store.setExec(exec);
    if (exec.status === 'running') {
      connect(exec.id);
      startPolling(exec.id);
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
  if (id && !(await watch(id))) remember(null);
}

/** Shows a proposal as the compared plan: routes faint on the map, bars on the timeline from at_s. */
export async function showProposal(opts: { quiet?: boolean } = {}): Promise<boolean> {
  const exec = store.exec;
  const p = exec?.proposal;
  if (!exec || !p) return false;
  // the proposal's times count from at_s: place it there on this execution's timeline
  store.updateExec(exec.id, (e) => ({ ...e, planStart: { ...e.planStart, [p.plan_id]: p.at_s } }));
  const plan = await showPlan(p.plan_id, { compare: true });
  if (!plan) return false;
  if (store.exec?.id !== exec.id) return false;
  // a newer proposal came in while this one loaded: show that one instead
  if (store.exec.proposal && store.exec.proposal.plan_id !== p.plan_id) return showProposal(opts);
  if (!opts.quiet) toast(`Showing the replan proposal (plan ${p.plan_id}) as the compared plan, from ${Math.round(p.at_s)} s.`, 'info', 3000);
  return true;
}

export function hideProposal(): void {
  const p = store.exec?.proposal;
  if (p && store.comparePlan?.id === p.plan_id) store.setCompare(null);
}

/** Carries out what the store's reducer asked for, for execution `id`. */
function perform(id: string, effects: Effect[], previousProposal: string | null): void {
  for (const e of effects) {
    switch (e.kind) {
      case 'toast':
        toast(e.text, e.level, e.ms);
        break;
      case 'switched':
        void showSwitched(id, e.planId);
        break;
      case 'finished':
        finish(id, e.status);
        break;
      case 'proposal':
        // the operator was looking at the previous proposal: show the new one in its place
        if (previousProposal && store.comparePlan?.id === previousProposal) void showProposal({ quiet: true });
        break;
      case 'alert':
      case 'event':
        break; // the store announced them
    }
  }
}

/** The execution now follows `planId` (a replan, ours or another console's): show that plan. */
async function showSwitched(id: string, planId: string): Promise<void> {
  if (store.plan?.id === planId) return;
  const p = await showPlan(planId);
  if (!p || store.exec?.id !== id || store.missionId === p.mission_id) return;
  try {
    const sm = await api.getMission(p.mission_id);
    if (store.plan?.id === planId) store.setMission(sm.mission, p.mission_id, { saved: true, label: 'replan' });
  } catch {
    /* keep the editor as it is */
  }
}

/** A server message for execution `id`, from its stream. */
export function onMessage(id: string, msg: ExecutionMessage): void {
  const before = store.exec?.proposal?.plan_id ?? null;
  const r = store.applyExecMessage(id, msg, store.driftThresholdS);
  if (r) perform(id, r.effects, before);
}

function connect(id: string): void {
  closeSocket();
  let sock: WebSocket;
  try {
    sock = new WebSocket(wsUrl(`ws/executions/${encodeURIComponent(id)}`, currentToken()));
  } catch (e) {
    reportError(e, 'Opening the execution stream');
    return;
  }
  ws = sock;
  sock.onopen = () => {
    reconnectDelay = 1000;
    store.updateExec(id, (e) => ({ ...e, connected: true }));
  };
  sock.onmessage = (ev) => {
    let msg: ExecutionMessage;
    try {
      msg = JSON.parse(String(ev.data)) as ExecutionMessage;
    } catch {
      return;
    }
    onMessage(id, msg);
  };
  sock.onclose = () => {
    if (ws === sock) ws = null;
    void checkServer(); // a stream that closes under a running execution: is the server still there?
    const e = store.updateExec(id, (x) => ({ ...x, connected: false }));
    if (e && e.status === 'running') {
      reconnectTimer = window.setTimeout(() => {
        reconnectTimer = null;
        if (store.exec?.id === id && store.exec.status === 'running') connect(id);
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

function startPolling(id: string): void {
  if (pollTimer) window.clearInterval(pollTimer);
  const tick = async () => {
    if (store.exec?.id !== id) return;
    try {
      const doc = await api.getExecution(id);
      const wasRunning = store.exec?.status === 'running';
      const before = store.exec?.proposal?.plan_id ?? null;
      perform(id, store.applyExecView(id, doc), before);
      if (wasRunning && doc.status !== 'running') finish(id, doc.status);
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

let finished: string | null = null;

function finish(id: string, status: string): void {
  if (store.exec?.id !== id) return;
  closeSocket();
  stopPolling();
  store.updateExec(id, (e) => ({ ...e, status }));
  const key = `${id}|${status}|${store.exec.planId}`;
  if (finished === key) return; // the stream and the poll both saw it
  finished = key;
  const left = store.exec.tasksLeft;
  toast(`Execution ${id} ${status}${left.length ? `: tasks not delivered: ${left.join(', ')}` : ''}.`, status === 'done' ? 'ok' : 'warn', left.length ? 9000 : 4500);
  void (async () => {
    try {
      const doc = await api.getExecution(id);
      store.applyExecView(id, doc);
    } catch {
      /* keep what we have */
    }
  })();
}

/** Stops the watched execution: every vehicle, or only `vehicles`. The server answers within a couple
 * of seconds; what it has not had acknowledged yet it says (`stopping`), and the execution is over
 * only when the server says so: until then its stop buttons stay. */
export async function abort(vehicles?: string[]): Promise<void> {
  const exec = store.exec;
  if (!exec || exec.status !== 'running') return;
  try {
    const doc = await api.abort(exec.id, vehicles);
    store.applyExecView(exec.id, doc);
    const waiting = Object.keys(doc.stopping);
    if (doc.status !== 'running') finish(exec.id, doc.status);
    else if (waiting.length) toast(`Stop sent; not acknowledged yet by ${waiting.join(', ')}: the server goes on asking.`, 'warn', 7000);
    else toast(`Stopped ${vehicles ? vehicles.join(', ') : 'every vehicle'}.`, 'warn');
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) tokenRejected();
    reportError(e, 'Aborting');
  }
}

/** Stops watching (the execution itself goes on on the server if still running). */
export function detach(): void {
  closeSocket();
  stopPolling();
  remember(null);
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
  const remaining = source.filter((t) => baseIds.has(t.id) && !delivered.includes(t.id));
  const added = source.filter((t) => !baseIds.has(t.id));
  return { remaining, added, delivered };
}

/** A replan to confirm: planned from the fleet's state now for `vehicles` (default: the server's, not
 * the stopped or failed ones), with the tasks still to deliver and the contacts drawn since; not
 * switched to. Null when it could not be asked (read-only, an error already said). */
export async function previewReplan(engine: string, timeLimitS: number, vehicles?: string[]): Promise<ReplanPreview | null> {
  const exec = store.exec;
  if (!exec) return null;
  if (store.readOnly) {
    toast('Read-only: log in with the operator token to replan.', 'warn');
    return null;
  }
  const { remaining, added } = replanTasks();
  store.setBusy('replan', true);
  try {
    return await api.previewReplan(exec.id, { engine, time_limit_s: timeLimitS, tasks: [...remaining, ...added], ...(vehicles ? { vehicles } : {}) });
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) tokenRejected();
    reportError(e, 'Replanning');
    return null;
  } finally {
    store.setBusy('replan', false);
  }
}

/** Switches the execution to its proposal `plan` (the server checks it is still its latest and the
 * fleet still as it was planned from: its refusal is thrown, for the dialog to say). */
export async function adoptPlan(plan: PlanDocument): Promise<PlanDocument> {
  const exec = store.exec;
  if (!exec) throw new Error('no execution is watched');
  const wasConnected = exec.connected;
  const doc = await api.switchPlan(exec.id, plan.id);
  const resumed = exec.status !== 'running';
  store.updateExec(exec.id, (e) => ({
    ...e,
    planId: plan.id,
    planStart: plan.id in e.planStart ? e.planStart : { ...e.planStart, [plan.id]: e.simTime },
    // the server resumes a finished or aborted execution on the new plan
    status: 'running',
  }));
  store.applyExecView(exec.id, doc);
  if (resumed) {
    finished = null;
    connect(exec.id);
    startPolling(exec.id);
  }
  try {
    const sm = await api.getMission(plan.mission_id);
    store.setMission(sm.mission, plan.mission_id, { saved: true, label: 'replan', keepUndo: false });
    store.setPlan(plan, sm.mission);
  } catch {
    await showPlan(plan);
  }
  // a watching stream says so too (event replanned)
  if (!wasConnected) toast(`Replanned: plan ${plan.id} (new mission ${plan.mission_id}), makespan ${Math.round(plan.makespan_s ?? 0)} s. The fleet continues on it.`, 'ok', 7000);
  return plan;
}

/** The proposal is not wanted (the simulated fleet, waiting for it, goes on). */
export async function dismissProposal(): Promise<void> {
  const exec = store.exec;
  if (!exec || store.readOnly) return;
  try {
    store.applyExecView(exec.id, await api.dismissProposal(exec.id));
  } catch {
    /* over, or the server gone: nothing waits for it */
  }
}

/** Brings a stopped or failed vehicle home: its own plan to its depot, delivering what it holds. */
export async function bringHome(vehicle: string): Promise<boolean> {
  const exec = store.exec;
  if (!exec) return false;
  try {
    const doc = await api.bringHome(exec.id, vehicle);
    const resumed = exec.status !== 'running';
    store.applyExecView(exec.id, doc);
    if (resumed && doc.status === 'running') {
      finished = null;
      connect(exec.id);
      startPolling(exec.id);
    }
    return true;
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) tokenRejected();
    reportError(e, `Bringing ${vehicle} home`);
    return false;
  }
}
