// Files in and out: mission JSON, tasks as GeoJSON, keep-out areas (GeoJSON) and depth (a DUNE
// bathymetry ini, XYZ soundings) read by the server, PDDL texts, per-vehicle IMC plans.
import { api } from './api/client';
import type { PlanDocument } from './api/models';
import { depthFormatOf, mergeKeepOut } from './lib/chart';
import { featuresToTasks, fleetPayloads, missionFromJson, tasksToFeatureCollection, usedIds } from './lib/geo';
import { store } from './state';
import { download, h, pickFile, pickLocalFile, reportError, toast } from './ui';

function safeName(s: string): string {
  return s.replace(/[^A-Za-z0-9_.-]+/g, '_').slice(0, 80) || 'mission';
}

export function exportMission(): void {
  const json = JSON.stringify(store.mission, null, 2);
  download(`${safeName(store.mission.name)}.mission.json`, json, 'application/json');
}

export async function importMission(): Promise<void> {
  if (store.readOnly) return void toast('Read-only: log in with the operator token to import.', 'warn');
  const f = await pickFile('.json,application/json', 'import-mission-file');
  if (!f) return;
  try {
    const { mission } = missionFromJson(JSON.parse(f.text));
    // an imported document is a new mission until saved
    store.setMission(mission, null, { saved: false, label: `import ${f.name}`, keepUndo: true });
    store.setPlan(null, null);
    toast(`Imported "${mission.name}" (${mission.vehicles.length} vehicles, ${mission.tasks.length} tasks). Save it to store it.`, 'ok');
  } catch (e) {
    reportError(e, `Importing ${f.name}`);
  }
}

export function exportTasks(): void {
  const fc = tasksToFeatureCollection(store.mission.tasks);
  download(`${safeName(store.mission.name)}.tasks.geojson`, JSON.stringify(fc, null, 2), 'application/geo+json');
}

export async function importTasks(): Promise<void> {
  if (store.readOnly) return void toast('Read-only: log in with the operator token to import.', 'warn');
  const f = await pickFile('.geojson,.json,application/geo+json,application/json', 'import-tasks-file');
  if (!f) return;
  try {
    const carried = [...fleetPayloads(store.mission)];
    const { tasks, skipped } = featuresToTasks(JSON.parse(f.text), usedIds(store.mission), carried[0] ?? 'sidescan');
    if (!tasks.length) {
      toast(`No polygons or points in ${f.name}${skipped.length ? ` (${skipped.slice(0, 3).join('; ')})` : ''}.`, 'warn');
      return;
    }
    store.editMission(`import ${tasks.length} task(s)`, (m) => m.tasks.push(...tasks));
    toast(`Imported ${tasks.length} task(s) from ${f.name}${skipped.length ? `; skipped ${skipped.length}: ${skipped.slice(0, 2).join('; ')}` : ''}.`, skipped.length ? 'warn' : 'ok');
  } catch (e) {
    reportError(e, `Importing ${f.name}`);
  }
}

/** Keep-out areas from a GeoJSON file (its polygons; the server reads it, nothing is stored). */
export async function importKeepOut(): Promise<void> {
  if (store.readOnly) return void toast('Read-only: log in with the operator token to import.', 'warn');
  const f = await pickLocalFile('.geojson,.json,application/geo+json,application/json', 'import-keepout-file');
  if (!f) return;
  try {
    const r = await api.importKeepOut(f.name, f);
    const n = r.keep_out.length;
    if (!store.editMission(`import ${n} keep-out area(s)`, (m) => (m.keep_out = mergeKeepOut(m.keep_out, r.keep_out)))) return;
    toast(`Imported ${n} keep-out area(s) from ${f.name}${r.skipped.length ? `; skipped ${r.skipped.slice(0, 3).join(', ')}` : ''}.`, r.skipped.length ? 'warn' : 'ok');
  } catch (e) {
    reportError(e, `Importing keep-out areas from ${f.name}`);
  }
}

/** The mission's depth from a file: a DUNE bathymetry ini, XYZ / CSV soundings (lon lat depth), or a
 * grid when the server reads them. It replaces the depth the mission had (Ctrl+Z brings it back). */
export async function importDepth(): Promise<void> {
  if (store.readOnly) return void toast('Read-only: log in with the operator token to import.', 'warn');
  const f = await pickLocalFile('.ini,.xyz,.csv,.txt,.dat,.tif,.tiff,.nc', 'import-depth-file');
  if (!f) return;
  const format = depthFormatOf(f.name);
  if (!format) return void toast(`${f.name}: depth is a DUNE bathymetry (.ini), XYZ soundings (.xyz, .csv, .txt) or a grid (.tif).`, 'warn', 7000);
  try {
    const r = await api.importDepth(format, f.name, f);
    if (!store.editMission(`import depth from ${f.name}`, (m) => (m.depth = { soundings: r.soundings, source: r.source }))) return;
    toast(`Depth from ${f.name}: ${r.count.toLocaleString('en')} soundings, ${r.min_m}–${r.max_m} m.`, 'ok');
  } catch (e) {
    reportError(e, `Importing depth from ${f.name}`);
  }
}

export async function downloadPddl(plan: PlanDocument, which: 'domain' | 'problem' | 'plan' | 'all'): Promise<void> {
  try {
    const texts = await api.pddl(plan.id);
    const files: [string, string][] = [];
    if (which === 'domain' || which === 'all') files.push([`${plan.id}.domain.pddl`, texts.domain]);
    if (which === 'problem' || which === 'all') files.push([`${plan.id}.problem.pddl`, texts.problem]);
    if (which === 'plan' || which === 'all') files.push([`${plan.id}.plan.txt`, texts.plan ?? '']);
    for (const [name, text] of files) download(name, text ?? '', 'text/plain');
  } catch (e) {
    reportError(e, 'Downloading PDDL');
  }
}

/** A download link per vehicle for its IMC PlanSpecification (fetched with the token). */
export function imcLink(plan: PlanDocument, vehicle: string): HTMLAnchorElement {
  const href = api.imcUrl(plan.id, vehicle);
  const a = h('a', { href, download: `${plan.id}-${vehicle}.imc`, class: 'btn btn-small', 'data-testid': `imc-link-${vehicle}`, title: `IMC PlanSpecification for ${vehicle}` }, `IMC ${vehicle}`) as HTMLAnchorElement;
  a.addEventListener('click', async (e) => {
    e.preventDefault();
    try {
      const blob = await api.imc(plan.id, vehicle);
      download(`${plan.id}-${vehicle}.imc`, blob);
    } catch (err) {
      reportError(err, `Downloading the IMC plan of ${vehicle}`);
    }
  });
  return a;
}
