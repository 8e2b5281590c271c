// Planning: save, subscribe to the solver's progress, POST the plan, show the result; the
// mission's plan list; figures per vehicle and comparisons between plans.
import { ApiError, api, wsUrl } from './api/client';
import type { ProgressMessage } from './api/messages';
import type { Mission, PlanDocument, Relaxation, Solving } from './api/models';
import { currentToken, tokenRejected } from './auth';
import { coverage } from './coverage';
import { Emitter } from './lib/emitter';
import { haversineM, pathLengthM } from './lib/geo';
import { type PlanProgress, progressStep } from './lib/progress';
import { saveMission } from './missions';
import { store } from './state';
import { reportError, toast } from './ui';


export const planEvents = new Emitter<{ progress: PlanProgress[]; status: { text: string; kind: 'idle' | 'busy' | 'ok' | 'bad' } }>();

/** Lists the mission's stored plans, newest first. */
export async function refreshPlans(missionId: string | null = store.missionId): Promise<void> {
  if (!missionId) {
    store.setPlans([]);
    return;
  }
  try {
    const list = await api.listPlans(missionId);
    if (missionId !== store.missionId) return;
    store.setPlans([...list].sort((a, b) => b.created_at.localeCompare(a.created_at)));
  } catch (e) {
    if (!(e instanceof ApiError && e.status === 404)) reportError(e, 'Listing plans');
    store.setPlans([]);
  }
}

/** A plan document, not the 202 `Solving` answer (which has no steps). */
function isPlan(p: PlanDocument | Solving): p is PlanDocument {
  return 'steps' in p;
}

/** Shows a plan (document or id): routes, timeline, figures, diagnosis; ahead of the coverage estimates. */
export function showPlan(planOrId: PlanDocument | string, opts: { compare?: boolean } = {}): Promise<PlanDocument | null> {
  return coverage.whileHeld(() => showPlanNow(planOrId, opts));
}

async function showPlanNow(planOrId: PlanDocument | string, opts: { compare?: boolean }): Promise<PlanDocument | null> {
  let got: PlanDocument | Solving;
  try {
    got = typeof planOrId === 'string' ? await api.getPlan(planOrId) : planOrId;
  } catch (e) {
    reportError(e, 'Loading the plan');
    return null;
  }
  if (!isPlan(got)) {
    // 202: the server is still solving it
    toast(`Plan ${got.id} is still being solved.`, 'info', 2500);
    return null;
  }
  const plan = got;
  if (opts.compare) {
    store.setCompare(plan);
    return plan;
  }
  let pm: Mission | null = null;
  if (plan.mission_id === store.missionId && !store.dirty) pm = JSON.parse(JSON.stringify(store.mission)) as Mission;
  else {
    try {
      pm = (await api.getMission(plan.mission_id)).mission;
    } catch {
      pm = plan.mission_id === store.missionId ? (JSON.parse(JSON.stringify(store.mission)) as Mission) : null;
    }
  }
  store.setPlan(plan, pm);
  return plan;
}

function sleep(ms: number): Promise<void> {
  return new Promise((r) => window.setTimeout(r, ms));
}

/** Opens the progress socket before planning; resolves once open (or after a short wait). */
function openProgress(missionId: string, onMsg: (m: ProgressMessage) => void): Promise<WebSocket | null> {
  return new Promise((resolve) => {
    let ws: WebSocket;
    try {
      ws = new WebSocket(wsUrl(`ws/missions/${encodeURIComponent(missionId)}/progress`, currentToken()));
    } catch {
      resolve(null);
      return;
    }
    const timer = window.setTimeout(() => resolve(ws.readyState === WebSocket.OPEN ? ws : null), 1500);
    ws.onopen = () => {
      window.clearTimeout(timer);
      resolve(ws);
    };
    ws.onerror = () => {
      window.clearTimeout(timer);
      resolve(null);
    };
    ws.onmessage = (ev) => {
      let msg: ProgressMessage;
      try {
        msg = JSON.parse(String(ev.data)) as ProgressMessage;
      } catch {
        return; // not JSON
      }
      onMsg(msg);
    };
  });
}

let solvingPlanId: string | null = null;

/** Asks the server to stop the solve in progress (it answers with the best plan so far). */
export async function cancelPlanning(): Promise<void> {
  if (!store.planning || !solvingPlanId) {
    toast('No solve to cancel yet.', 'info', 2000);
    return;
  }
  try {
    await api.cancelPlan(solvingPlanId);
    planEvents.emit('status', { text: 'cancelling: the planner stops with its best plan so far…', kind: 'busy' });
  } catch (e) {
    reportError(e, 'Cancelling the solve');
  }
}

export interface PlanOptions {
  engine: string;
  timeLimitS: number;
}

/** Save if needed, then plan. Resolves with the plan document, or null. */
export async function runPlan(opts: PlanOptions): Promise<PlanDocument | null> {
  if (store.planning) {
    toast('The planner is already working on this mission.', 'info');
    return null;
  }
  if (store.readOnly) {
    toast('Read-only: log in with the operator token to plan.', 'warn');
    return null;
  }
  if (!store.mission.tasks.length) {
    toast('Nothing to plan: draw at least one survey area or contact.', 'warn');
    return null;
  }
  store.setBusy('plan', true);
  const progress: PlanProgress[] = [];
  planEvents.emit('progress', progress);
  planEvents.emit('status', { text: 'saving…', kind: 'busy' });
  let ws: WebSocket | null = null;
  try {
    const id = store.dirty || !store.missionId ? await saveMission({ quiet: true }) : store.missionId;
    if (!id) {
      planEvents.emit('status', { text: 'not planned: the mission could not be saved', kind: 'bad' });
      return null;
    }
    solvingPlanId = null;
    ws = await openProgress(id, (msg) => {
      const r = progressStep(msg, solvingPlanId);
      solvingPlanId = r.solving;
      if (r.point) {
        progress.push(r.point);
        planEvents.emit('progress', progress);
        planEvents.emit('status', { text: `solving… best makespan so far ${Math.round(r.point.makespan_s)} s (${r.point.engine}, ${r.point.t_s.toFixed(1)} s)`, kind: 'busy' });
      }
    });
    const started = performance.now();
    const ticker = window.setInterval(() => {
      if (!progress.length) planEvents.emit('status', { text: `solving… ${((performance.now() - started) / 1000).toFixed(0)} s of ${opts.timeLimitS} s`, kind: 'busy' });
    }, 500);
    let plan: PlanDocument | null = null;
    try {
      for (let attempt = 0; ; attempt++) {
        try {
          plan = await api.plan(id, opts.engine, opts.timeLimitS);
          break;
        } catch (e) {
          if (e instanceof ApiError && e.status === 503 && attempt < 5) {
            const wait = Math.max(1, Math.min(60, e.retryAfterS ?? 3));
            for (let s = wait; s > 0; s--) {
              planEvents.emit('status', { text: `planner busy, retrying in ${s} s (try ${attempt + 2} of 6)`, kind: 'busy' });
              await sleep(1000);
            }
            continue;
          }
          throw e;
        }
      }
    } finally {
      window.clearInterval(ticker);
    }
    if (!plan) return null;
    for (const imp of plan.improvements ?? []) {
      if (!progress.some((p) => Math.abs(p.t_s - imp.t_s) < 0.05 && Math.abs(p.makespan_s - imp.makespan_s) < 0.05)) progress.push({ engine: plan.engine, t_s: imp.t_s, makespan_s: imp.makespan_s });
    }
    progress.sort((a, b) => a.t_s - b.t_s);
    planEvents.emit('progress', progress);
    store.setCompare(null);
    await showPlan(plan);
    const ok = plan.status === 'solved';
    planEvents.emit('status', {
      text: ok ? `solved by ${plan.engine}: makespan ${Math.round(plan.makespan_s ?? 0)} s in ${plan.solve_time_s.toFixed(1)} s` : `${plan.status}: ${plan.diagnosis?.summary ?? plan.message ?? 'no plan'}`,
      kind: ok ? 'ok' : 'bad',
    });
    toast(ok ? `Plan ready: makespan ${Math.round(plan.makespan_s ?? 0)} s.` : `No plan (${plan.status}). See the diagnosis.`, ok ? 'ok' : 'warn');
    void refreshPlans(plan.mission_id);
    return plan;
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) tokenRejected();
    planEvents.emit('status', { text: `planning failed: ${e instanceof ApiError ? e.detail : String(e)}`, kind: 'bad' });
    reportError(e, 'Planning');
    return null;
  } finally {
    solvingPlanId = null;
    store.setBusy('plan', false);
    if (ws) {
      const w = ws;
      window.setTimeout(() => w.close(), 300);
    }
  }
}

/** Applies a diagnosis relaxation to the mission, saves it and plans again. */
export async function applyRelaxation(r: Relaxation, opts: PlanOptions): Promise<void> {
  const plan = store.plan;
  if (store.readOnly) {
    toast('Read-only: log in with the operator token.', 'warn');
    return;
  }
  if (r.kind === 'move_point' || r.kind === 'other_vehicle') {
    // the operator's to do on the map or in the fleet: the console cannot guess where, or which
    const id = r.task ?? r.vehicle ?? null;
    if (id) store.select(id);
    toast(`${r.message || r.kind}${r.kind === 'move_point' ? ' Move it on the map (Move, M), then plan again.' : ''}`, 'info', 7000);
    return;
  }
  if (plan && plan.mission_id !== store.missionId) {
    try {
      const sm = await api.getMission(plan.mission_id);
      store.setMission(sm.mission, plan.mission_id, { saved: true, label: 'load for relaxation', keepUndo: true });
    } catch (e) {
      reportError(e, 'Loading the plan’s mission');
      return;
    }
  }
  const ok = store.editMission(r.message || r.kind, (m) => {
    switch (r.kind) {
      case 'drop_task':
        m.tasks = m.tasks.filter((t) => t.id !== r.task);
        break;
      case 'change_payload': {
        const t = m.tasks.find((x) => x.id === r.task);
        if (t && r.payload) t.payload = r.payload;
        break;
      }
      case 'raise_battery': {
        const v = m.vehicles.find((x) => x.id === r.vehicle);
        if (v && r.battery_wh != null) v.battery_wh = Math.max(v.battery_wh, Math.ceil(r.battery_wh));
        break;
      }
      case 'enable_vehicle': {
        const v = m.vehicles.find((x) => x.id === r.vehicle);
        if (v) v.available = true;
        break;
      }
      case 'lower_min_depth': {
        const v = m.vehicles.find((x) => x.id === r.vehicle);
        if (v && r.min_depth_m != null) v.min_depth_m = Math.max(0, r.min_depth_m);
        break;
      }
      case 'add_payload': {
        const v = m.vehicles.find((x) => x.id === r.vehicle);
        if (v && r.payload && !v.payloads.includes(r.payload)) v.payloads.push(r.payload);
        break;
      }
      default:
        toast(`This console does not know the relaxation "${r.kind}".`, 'warn');
    }
  });
  if (!ok) return;
  toast(`Applied: ${r.message || r.kind}. Saving and planning again…`, 'info', 2500);
  const id = await saveMission({ quiet: true });
  if (!id) return;
  await runPlan(opts);
}

// ---- figures ----

export interface VehicleFigures {
  vehicle: string;
  steps: number;
  end_s: number;
  busy_s: number;
  distance_m: number;
  energy_wh: number;
  battery_wh: number | null;
  battery_left_wh: number | null;
  byAction: Record<string, number>;
}

export function vehicleFigures(plan: PlanDocument, mission: Mission | null): VehicleFigures[] {
  const rows = new Map<string, VehicleFigures>();
  const order = mission?.vehicles.map((v) => v.id) ?? [];
  for (const s of plan.steps) {
    let r = rows.get(s.vehicle);
    if (!r) {
      const v = mission?.vehicles.find((x) => x.id === s.vehicle);
      r = { vehicle: s.vehicle, steps: 0, end_s: 0, busy_s: 0, distance_m: 0, energy_wh: 0, battery_wh: v ? v.battery_wh : null, battery_left_wh: null, byAction: {} };
      rows.set(s.vehicle, r);
    }
    r.steps++;
    r.end_s = Math.max(r.end_s, s.start_s + s.duration_s);
    r.busy_s += s.duration_s;
    r.energy_wh += s.energy_wh;
    r.byAction[s.action] = (r.byAction[s.action] ?? 0) + s.duration_s;
    if (s.action === 'move' || s.action === 'survey') {
      if (s.path && s.path.length > 1) r.distance_m += pathLengthM(s.path);
      else {
        const a = plan.locations[s.from];
        const b = plan.locations[s.to];
        if (a && b) r.distance_m += haversineM(a, b);
      }
    }
  }
  for (const r of rows.values()) if (r.battery_wh !== null) r.battery_left_wh = r.battery_wh - r.energy_wh;
  return [...rows.values()].sort((a, b) => {
    const ia = order.indexOf(a.vehicle), ib = order.indexOf(b.vehicle);
    return (ia < 0 ? 1e9 : ia) - (ib < 0 ? 1e9 : ib) || a.vehicle.localeCompare(b.vehicle);
  });
}

export function lowerBoundGap(p: Pick<PlanDocument, 'makespan_s' | 'lower_bound_s'>): number | null {
  if (p.makespan_s == null || p.lower_bound_s == null || !(p.makespan_s > 0)) return null;
  return Math.max(0, (p.makespan_s - p.lower_bound_s) / p.makespan_s);
}
