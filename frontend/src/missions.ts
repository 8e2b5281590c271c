// Storing and loading missions (POST/PUT/GET/DELETE /api/missions).
import { ApiError, api, formatLoc } from './api/client';
import type { Mission, MissionSummary, ValidationDetail } from './api/models';
import { tokenRejected } from './auth';
import { Emitter } from './lib/emitter';
import { store } from './state';
import { confirmDialog, reportError, toast } from './ui';

export const missionEvents = new Emitter<{ list: MissionSummary[]; problems: string[] }>();
export let missionList: MissionSummary[] = [];

/** Puts a FastAPI error location in the operator's words, naming tasks and vehicles by id. */
export function describeLoc(loc: (string | number)[], m: Mission): string {
  const parts = loc[0] === 'body' ? loc.slice(1) : loc;
  const out: string[] = [];
  for (let i = 0; i < parts.length; i++) {
    const p = parts[i];
    const next = parts[i + 1];
    if ((p === 'tasks' || p === 'vehicles') && typeof next === 'number') {
      const item = p === 'tasks' ? m.tasks[next] : m.vehicles[next];
      out.push(`${p === 'tasks' ? 'task' : 'vehicle'} ${item ? `"${item.id}"` : `#${next + 1}`}`);
      i++;
      continue;
    }
    if (p === 'survey' || p === 'sample') continue; // discriminator tags in pydantic locations
    out.push(String(p));
  }
  return out.join(' › ') || formatLoc(loc);
}

export function problemsFrom(e: unknown, m: Mission): string[] {
  if (e instanceof ApiError && e.fields.length) return e.fields.map((f: ValidationDetail) => `${describeLoc(f.loc, m)}: ${f.msg}`);
  if (e instanceof ApiError) return [e.detail];
  return [String(e)];
}

/** Client-side checks that save the operator a round trip. */
export function localProblems(m: Mission): string[] {
  const out: string[] = [];
  if (!m.name.trim()) out.push('the mission needs a name');
  if (!m.vehicles.length) out.push('the fleet needs at least one vehicle');
  for (const v of m.vehicles) {
    if (!(v.speed_mps > 0)) out.push(`vehicle "${v.id}": speed must be above 0`);
    if (!(v.battery_wh >= 0)) out.push(`vehicle "${v.id}": battery cannot be negative`);
  }
  return out;
}

export async function refreshMissionList(): Promise<void> {
  try {
    const list = await api.listMissions();
    missionList = list;
    missionList.sort((a, b) => String(b.updated_at ?? b.created_at ?? '').localeCompare(String(a.updated_at ?? a.created_at ?? '')));
    missionEvents.emit('list', missionList);
  } catch (e) {
    reportError(e, 'Listing missions');
  }
}

let saving: Promise<string | null> | null = null;

/** Saves the mission (POST when new, PUT otherwise). Resolves with its id, or null on failure. */
export function saveMission(opts: { quiet?: boolean } = {}): Promise<string | null> {
  saving ??= doSave(opts).finally(() => {
    saving = null;
  });
  return saving;
}

async function doSave(opts: { quiet?: boolean }): Promise<string | null> {
  if (store.readOnly) {
    toast('Read-only: log in with the operator token to save.', 'warn');
    return null;
  }
  const m = store.mission;
  const local = localProblems(m);
  if (local.length) {
    missionEvents.emit('problems', local);
    toast(`Cannot save: ${local[0]}.`, 'error');
    return null;
  }
  const snapshot = JSON.parse(JSON.stringify(m)) as Mission;
  const json = JSON.stringify(snapshot);
  store.setBusy('save', true);
  try {
    let id = store.missionId;
    if (id) {
      try {
        await api.updateMission(id, snapshot);
      } catch (e) {
        if (e instanceof ApiError && e.status === 404) id = null;
        else throw e;
      }
    }
    if (!id) {
      const r = await api.createMission(snapshot);
      id = r.id;
    }
    // edits made while the request ran stay unsaved
    const saved: string = id;
    store.markSaved(saved, JSON.stringify(store.mission) === json);
    missionEvents.emit('problems', []);
    if (!opts.quiet) toast(`Saved mission "${snapshot.name}" (${id}).`, 'ok', 2500);
    void refreshMissionList();
    return saved;
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) tokenRejected();
    missionEvents.emit('problems', problemsFrom(e, snapshot));
    reportError(e, 'Saving the mission');
    return null;
  } finally {
    store.setBusy('save', false);
  }
}

export async function loadMission(id: string): Promise<boolean> {
  try {
    const r = await api.getMission(id);
    store.setMission(r.mission, r.id, { saved: true, label: 'load' });
    store.setPlan(null, null);
    store.setCompare(null);
    missionEvents.emit('problems', []);
    toast(`Loaded mission "${r.mission.name}".`, 'ok', 2000);
    return true;
  } catch (e) {
    reportError(e, 'Loading the mission');
    return false;
  }
}

export async function deleteMission(id: string): Promise<void> {
  if (store.readOnly) return;
  const summary = missionList.find((x) => x.id === id);
  if (!(await confirmDialog(`Delete mission "${summary?.name ?? id}" from the server? Its plans go with it.`, 'Delete', true))) return;
  try {
    await api.deleteMission(id);
    if (store.missionId === id) store.forgetMissionId();
    toast('Mission deleted.', 'ok', 2000);
    void refreshMissionList();
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) tokenRejected();
    reportError(e, 'Deleting the mission');
  }
}
