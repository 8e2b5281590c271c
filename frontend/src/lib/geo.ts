// Pure geometry and GeoJSON helpers (no Leaflet, no DOM): unit-tested in tests/geo.test.ts.
import type { Depth, KeepOutArea, LonLat, Mission, PolygonGeometry, SampleTask, SurveyTask, Task, Vehicle } from '../api/models';

const R = 6371008.8; // mean Earth radius, m

export function haversineM(a: LonLat, b: LonLat): number {
  const toRad = Math.PI / 180;
  const dLat = (b[1] - a[1]) * toRad;
  const dLon = (b[0] - a[0]) * toRad;
  const s = Math.sin(dLat / 2) ** 2 + Math.cos(a[1] * toRad) * Math.cos(b[1] * toRad) * Math.sin(dLon / 2) ** 2;
  return 2 * R * Math.asin(Math.min(1, Math.sqrt(s)));
}

export function pathLengthM(path: LonLat[] | null | undefined): number {
  if (!path) return 0;
  let d = 0;
  for (let i = 1; i < path.length; i++) d += haversineM(path[i - 1], path[i]);
  return d;
}

/** Area of a ring in m² (local equirectangular projection; exact enough for harbour-sized areas). */
export function ringAreaM2(ring: LonLat[]): number {
  if (ring.length < 3) return 0;
  const lat0 = (ring.reduce((s, p) => s + p[1], 0) / ring.length) * (Math.PI / 180);
  const kx = (Math.PI / 180) * R * Math.cos(lat0);
  const ky = (Math.PI / 180) * R;
  let a = 0;
  for (let i = 0, j = ring.length - 1; i < ring.length; j = i++) {
    a += ring[j][0] * kx * (ring[i][1] * ky) - ring[i][0] * kx * (ring[j][1] * ky);
  }
  return Math.abs(a / 2);
}

export function polygonAreaM2(g: PolygonGeometry): number {
  const [shell, ...holes] = g.coordinates;
  if (!shell) return 0;
  return Math.max(0, ringAreaM2(shell) - holes.reduce((s, h) => s + ringAreaM2(h), 0));
}

export function roundCoord(x: number, digits = 7): number {
  const f = 10 ** digits;
  return Math.round(x * f) / f;
}

export function roundLonLat(p: LonLat): LonLat {
  return [roundCoord(p[0]), roundCoord(p[1])];
}

/** Closes a ring (first = last), drops consecutive duplicates, rounds to 1e-7 degrees. */
export function closeRing(ring: LonLat[]): LonLat[] {
  const out: LonLat[] = [];
  for (const p of ring) {
    const q = roundLonLat(p);
    const last = out[out.length - 1];
    if (!last || last[0] !== q[0] || last[1] !== q[1]) out.push(q);
  }
  if (out.length && (out[0][0] !== out[out.length - 1][0] || out[0][1] !== out[out.length - 1][1])) out.push([out[0][0], out[0][1]]);
  return out;
}

function segmentsCross(a: LonLat, b: LonLat, c: LonLat, d: LonLat): boolean {
  const o = (p: LonLat, q: LonLat, r: LonLat) => Math.sign((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]));
  const o1 = o(a, b, c), o2 = o(a, b, d), o3 = o(c, d, a), o4 = o(c, d, b);
  return o1 !== o2 && o3 !== o4 && o1 !== 0 && o2 !== 0 && o3 !== 0 && o4 !== 0;
}

/** True when two non-adjacent edges of a closed ring cross. */
export function ringSelfIntersects(ring: LonLat[]): boolean {
  const n = ring.length - 1; // closed: last = first
  for (let i = 0; i < n; i++) {
    for (let j = i + 1; j < n; j++) {
      if (Math.abs(i - j) <= 1 || (i === 0 && j === n - 1)) continue;
      if (segmentsCross(ring[i], ring[i + 1], ring[j], ring[j + 1])) return true;
    }
  }
  return false;
}

export function polygonCentroid(g: PolygonGeometry): LonLat {
  const ring = g.coordinates[0] ?? [];
  const pts = ring.length > 1 ? ring.slice(0, -1) : ring;
  const n = pts.length || 1;
  return [pts.reduce((s, p) => s + p[0], 0) / n, pts.reduce((s, p) => s + p[1], 0) / n];
}

export function taskAnchor(t: Task): LonLat {
  return t.type === 'survey' ? polygonCentroid(t.area) : t.point;
}

/** ids are compared case-insensitively and shared between vehicles and tasks (mission.py). */
export function usedIds(m: Pick<Mission, 'vehicles' | 'tasks'>): Set<string> {
  return new Set([...m.vehicles.map((v) => v.id.toLowerCase()), ...m.tasks.map((t) => t.id.toLowerCase())]);
}

export function nextId(prefix: string, used: Set<string>): string {
  for (let i = 1; ; i++) {
    const id = `${prefix}-${i}`;
    if (!used.has(id.toLowerCase())) return id;
  }
}

export const ID_RE = /^[A-Za-z0-9][A-Za-z0-9_.-]*$/;

export function sanitiseId(raw: string): string {
  let s = raw.trim().replace(/\s+/g, '-').replace(/[^A-Za-z0-9_.-]/g, '');
  s = s.replace(/^[^A-Za-z0-9]+/, '');
  return s.slice(0, 64);
}

// ---- GeoJSON <-> tasks ----

export interface TaskFeature {
  type: 'Feature';
  id?: string;
  geometry: { type: 'Polygon'; coordinates: LonLat[][] } | { type: 'Point'; coordinates: LonLat };
  properties: Record<string, unknown>;
}

export interface TaskFeatureCollection {
  type: 'FeatureCollection';
  features: TaskFeature[];
}

export function tasksToFeatureCollection(tasks: Task[]): TaskFeatureCollection {
  return {
    type: 'FeatureCollection',
    features: tasks.map((t): TaskFeature => {
      if (t.type === 'survey') {
        return {
          type: 'Feature',
          id: t.id,
          geometry: { type: 'Polygon', coordinates: t.area.coordinates.map((r) => r.map((p) => [p[0], p[1]] as LonLat)) },
          properties: { id: t.id, type: 'survey', payload: t.payload },
        };
      }
      const props: Record<string, unknown> = { id: t.id, type: 'sample', payload: t.payload };
      if (t.duration_s != null) props.duration_s = t.duration_s;
      return { type: 'Feature', id: t.id, geometry: { type: 'Point', coordinates: [t.point[0], t.point[1]] }, properties: props };
    }),
  };
}

export interface ImportResult {
  tasks: Task[];
  skipped: string[];
}

function isLonLat(v: unknown): v is LonLat {
  return Array.isArray(v) && v.length >= 2 && typeof v[0] === 'number' && typeof v[1] === 'number' && Number.isFinite(v[0]) && Number.isFinite(v[1]);
}

/**
 * Reads tasks from GeoJSON: a FeatureCollection, a Feature or a bare geometry. Polygons and
 * MultiPolygons become survey tasks, Points and MultiPoints sample tasks; other geometries are
 * skipped and reported. Ids come from properties.id or feature.id, made unique against `used`.
 */
export function featuresToTasks(raw: unknown, used: Set<string>, defaultPayload: string): ImportResult {
  const skipped: string[] = [];
  const tasks: Task[] = [];
  const taken = new Set(used);
  const features: { geometry: unknown; properties: Record<string, unknown>; id?: unknown }[] = [];
  const o = raw as Record<string, unknown> | null;
  if (!o || typeof o !== 'object') return { tasks, skipped: ['not a GeoJSON object'] };
  if (o.type === 'FeatureCollection' && Array.isArray(o.features)) {
    for (const f of o.features as Record<string, unknown>[]) {
      if (f && typeof f === 'object') features.push({ geometry: f.geometry, properties: (f.properties as Record<string, unknown>) ?? {}, id: f.id });
    }
  } else if (o.type === 'Feature') {
    features.push({ geometry: o.geometry, properties: (o.properties as Record<string, unknown>) ?? {}, id: o.id });
  } else if (typeof o.type === 'string') {
    features.push({ geometry: o, properties: {} });
  } else {
    return { tasks, skipped: ['not a GeoJSON object'] };
  }

  const claim = (wanted: unknown, prefix: string): string => {
    let id = typeof wanted === 'string' || typeof wanted === 'number' ? sanitiseId(String(wanted)) : '';
    if (!id || taken.has(id.toLowerCase())) id = nextId(id || prefix, taken);
    taken.add(id.toLowerCase());
    return id;
  };

  features.forEach((f, i) => {
    const g = f.geometry as { type?: string; coordinates?: unknown } | null;
    const props = f.properties;
    const payload = typeof props.payload === 'string' && props.payload ? props.payload : defaultPayload;
    const wantedId = props.id ?? props.name ?? f.id;
    if (!g || typeof g !== 'object') {
      skipped.push(`feature ${i}: no geometry`);
      return;
    }
    const polys: unknown[] = g.type === 'Polygon' ? [g.coordinates] : g.type === 'MultiPolygon' && Array.isArray(g.coordinates) ? g.coordinates : [];
    const points: unknown[] = g.type === 'Point' ? [g.coordinates] : g.type === 'MultiPoint' && Array.isArray(g.coordinates) ? g.coordinates : [];
    if (!polys.length && !points.length) {
      skipped.push(`feature ${i}: ${g.type ?? 'unknown'} geometry is neither polygon nor point`);
      return;
    }
    polys.forEach((rings, k) => {
      if (!Array.isArray(rings) || !rings.length || !rings.every((r) => Array.isArray(r) && r.every(isLonLat))) {
        skipped.push(`feature ${i}: malformed polygon`);
        return;
      }
      const coordinates = (rings as LonLat[][]).map((r) => closeRing(r.map((p) => [p[0], p[1]] as LonLat)));
      if (coordinates[0].length < 4) {
        skipped.push(`feature ${i}: polygon with fewer than 3 corners`);
        return;
      }
      const t: SurveyTask = {
        id: claim(polys.length > 1 ? (wantedId != null ? `${String(wantedId)}-${k + 1}` : undefined) : wantedId, 'area'),
        type: 'survey',
        payload,
        area: { type: 'Polygon', coordinates },
      };
      tasks.push(t);
    });
    points.forEach((p, k) => {
      if (!isLonLat(p)) {
        skipped.push(`feature ${i}: malformed point`);
        return;
      }
      const t: SampleTask = {
        id: claim(points.length > 1 ? (wantedId != null ? `${String(wantedId)}-${k + 1}` : undefined) : wantedId, 'contact'),
        type: 'sample',
        payload,
        point: roundLonLat([p[0], p[1]]),
      };
      const d = Number(props.duration_s);
      if (Number.isFinite(d) && d > 0) t.duration_s = d;
      tasks.push(t);
    });
  });
  return { tasks, skipped };
}

// ---- mission documents ----

export const DEFAULT_SETTINGS = { communicate_s: 60, sample_s: 60, keep_out_margin_m: 10 };

export function defaultVehicle(id: string, at: LonLat): Vehicle {
  return { id, depot: [at[0], at[1]], speed_mps: 1.0, battery_wh: 700, move_w: 14, payloads: ['sidescan', 'multibeam', 'camera', 'ctd'], available: true, altimeter: true, min_depth_m: 0 };
}

export function defaultMission(): Mission {
  return {
    name: 'leixoes-mission',
    vehicles: [defaultVehicle('noptilus-1', [-8.704, 41.186]), { ...defaultVehicle('noptilus-2', [-8.7034, 41.1852]), payloads: ['sidescan', 'ctd'] }],
    tasks: [],
    settings: { ...DEFAULT_SETTINGS },
  };
}

/**
 * Reads a mission document from an imported file: either the document itself or a stored
 * mission ({id, mission}). Throws an Error with a plain-words message when it is not one.
 */
export function missionFromJson(raw: unknown): { mission: Mission; id: string | null } {
  if (!raw || typeof raw !== 'object') throw new Error('the file is not a JSON object');
  let o = raw as Record<string, unknown>;
  let id: string | null = null;
  if (o.mission && typeof o.mission === 'object' && !Array.isArray(o.vehicles)) {
    id = typeof o.id === 'string' ? o.id : null;
    o = o.mission as Record<string, unknown>;
  }
  if (!Array.isArray(o.vehicles)) throw new Error('a mission needs a "vehicles" list');
  const name = typeof o.name === 'string' && o.name ? o.name : 'imported-mission';
  const vehicles: Vehicle[] = (o.vehicles as Record<string, unknown>[]).map((v, i) => {
    if (!v || typeof v !== 'object') throw new Error(`vehicles[${i}] is not an object`);
    if (!isLonLat(v.depot)) throw new Error(`vehicles[${i}].depot must be [lon, lat]`);
    const out: Vehicle = {
      id: String(v.id ?? `auv-${i + 1}`),
      depot: [v.depot[0], v.depot[1]],
      speed_mps: Number(v.speed_mps ?? 1),
      battery_wh: Number(v.battery_wh ?? 0),
      move_w: v.move_w === undefined ? 14 : Number(v.move_w),
      payloads: Array.isArray(v.payloads) ? v.payloads.map(String) : [],
      available: v.available === undefined ? true : Boolean(v.available),
      altimeter: v.altimeter === undefined ? true : Boolean(v.altimeter),
      min_depth_m: v.min_depth_m === undefined ? 0 : Number(v.min_depth_m),
    };
    if (isLonLat(v.position)) out.position = [v.position[0], v.position[1]];
    if (v.entities && typeof v.entities === 'object' && !Array.isArray(v.entities)) {
      out.entities = Object.fromEntries(Object.entries(v.entities as Record<string, unknown>)
        .map(([k, e]) => [k, e === null ? null : String(e)]));
    }
    return out;
  });
  const tasks: Task[] = [];
  const rawTasks = Array.isArray(o.tasks) ? (o.tasks as Record<string, unknown>[]) : [];
  rawTasks.forEach((t, i) => {
    if (!t || typeof t !== 'object') throw new Error(`tasks[${i}] is not an object`);
    if (t.type === 'survey') {
      const area = t.area as { type?: string; coordinates?: unknown } | undefined;
      if (!area || area.type !== 'Polygon' || !Array.isArray(area.coordinates)) throw new Error(`tasks[${i}].area must be a GeoJSON Polygon`);
      tasks.push({ id: String(t.id), type: 'survey', payload: String(t.payload), area: { type: 'Polygon', coordinates: area.coordinates as LonLat[][] } });
    } else if (t.type === 'sample') {
      if (!isLonLat(t.point)) throw new Error(`tasks[${i}].point must be [lon, lat]`);
      const s: SampleTask = { id: String(t.id), type: 'sample', payload: String(t.payload), point: [t.point[0], t.point[1]] };
      if (t.duration_s != null) s.duration_s = Number(t.duration_s);
      tasks.push(s);
    } else throw new Error(`tasks[${i}].type must be "survey" or "sample"`);
  });
  const m: Mission = { name, vehicles, tasks };
  if (o.payloads && typeof o.payloads === 'object') m.payloads = o.payloads as Mission['payloads'];
  const st = o.settings as Record<string, unknown> | undefined;
  m.settings = {
    communicate_s: Number(st?.communicate_s ?? DEFAULT_SETTINGS.communicate_s),
    sample_s: Number(st?.sample_s ?? DEFAULT_SETTINGS.sample_s),
    keep_out_margin_m: Number(st?.keep_out_margin_m ?? DEFAULT_SETTINGS.keep_out_margin_m),
  };
  // the chart (contract v1.2) is kept as it is: the server checks it when the mission is saved
  if (Array.isArray(o.keep_out)) m.keep_out = o.keep_out as KeepOutArea[];
  if (o.depth && typeof o.depth === 'object' && !Array.isArray(o.depth)) m.depth = o.depth as Depth;
  return { mission: m, id };
}

/** The payloads the available part of the fleet carries. */
export function fleetPayloads(m: Mission): Set<string> {
  const s = new Set<string>();
  for (const v of m.vehicles) if (v.available !== false) for (const p of v.payloads) s.add(p);
  return s;
}

/** Task ids whose payload no available vehicle carries. */
export function uncoveredTasks(m: Mission): string[] {
  const carried = fleetPayloads(m);
  return m.tasks.filter((t) => !carried.has(t.payload)).map((t) => t.id);
}

export function sameGeometry(a: Task, b: Task): boolean {
  if (a.type !== b.type) return false;
  if (a.type === 'survey' && b.type === 'survey') return JSON.stringify(a.area.coordinates) === JSON.stringify(b.area.coordinates);
  if (a.type === 'sample' && b.type === 'sample') return a.point[0] === b.point[0] && a.point[1] === b.point[1];
  return false;
}
