// The chart in the console (contract v1.2), pure helpers (no Leaflet, no DOM): depth colours and
// legend labels, what a plan depends on (to know it is stale), keep-out ids, depth file formats.
// Unit-tested in tests/chart.test.ts.
import type { ChartView, ChartWarning, DepthBand, DepthFormat, KeepOutArea, LonLat, Mission, Settings } from '../api/models';
import { nextId } from './geo';

// as on a nautical chart, shallow water is the darker blue and deep water fades to white (metres,
// colour): what a vehicle must mind stands out; a band's colour is taken at its middle
const DEPTH_STOPS: [number, [number, number, number]][] = [
  [0, [0x2f, 0x7f, 0xc8]],
  [2, [0x58, 0xa2, 0xdc]],
  [5, [0x8c, 0xc3, 0xeb]],
  [10, [0xbd, 0xdd, 0xf4]],
  [20, [0xe0, 0xf0, 0xfa]],
  [50, [0xf7, 0xfc, 0xff]],
];
/** drying heights (depth at or under 0: above the chart datum) */
export const DRYING_COLOR = '#c8d79a';

function hex(c: number[]): string {
  return `#${c.map((x) => Math.round(Math.max(0, Math.min(255, x))).toString(16).padStart(2, '0')).join('')}`;
}

/** The colour of water `depth` metres deep. */
export function depthColor(depth: number): string {
  if (!Number.isFinite(depth)) return hex(DEPTH_STOPS[DEPTH_STOPS.length - 1][1]);
  if (depth < 0) return DRYING_COLOR;
  for (let i = 1; i < DEPTH_STOPS.length; i++) {
    const [d1, c1] = DEPTH_STOPS[i];
    if (depth <= d1) {
      const [d0, c0] = DEPTH_STOPS[i - 1];
      const t = (depth - d0) / (d1 - d0);
      return hex(c0.map((x, k) => x + t * (c1[k] - x)));
    }
  }
  return hex(DEPTH_STOPS[DEPTH_STOPS.length - 1][1]);
}

/** A band's colour: the colour of its middle (a drying band, wholly under 0 m, is drying). */
export function bandColor(b: Pick<DepthBand, 'from_m' | 'to_m'>): string {
  if (b.to_m <= 0) return DRYING_COLOR;
  return depthColor((Math.max(b.from_m, 0) + b.to_m) / 2);
}

function fmtM(x: number): string {
  return Number.isInteger(x) ? String(x) : x.toFixed(1);
}

/** "0–2 m", "dries 1.5–0 m" */
export function bandLabel(b: Pick<DepthBand, 'from_m' | 'to_m'>): string {
  if (b.to_m <= 0) return `dries ${fmtM(-b.from_m)}–${fmtM(-b.to_m)} m`;
  return `${fmtM(b.from_m)}–${fmtM(b.to_m)} m`;
}

/** The pointer read-out's words for a depth (null: unknown). */
export function depthWords(d: number | null | undefined): string {
  if (d === null || d === undefined || !Number.isFinite(d)) return 'depth unknown';
  return d < 0 ? `dries ${(-d).toFixed(1)} m` : `depth ${d.toFixed(1)} m`;
}

// ---- what a plan depends on ----

/** The mission as the planner sees it, defaults filled (a stored mission has them, an edited one may
 * not), name left out: two missions with the same key get the same plan. */
export function planningKey(m: Mission): string {
  const vehicles = m.vehicles.map((v) => ({
    id: v.id,
    depot: v.depot,
    position: v.position ?? v.depot,
    speed_mps: v.speed_mps,
    battery_wh: v.battery_wh,
    move_w: v.move_w ?? 14,
    payloads: v.payloads,
    available: v.available ?? true,
    altimeter: v.altimeter ?? true,
    min_depth_m: v.min_depth_m ?? 0,
    entities: v.entities ?? null,
  }));
  const s: Partial<Settings> = m.settings ?? {};
  const settings = { communicate_s: s.communicate_s ?? 60, sample_s: s.sample_s ?? 60, keep_out_margin_m: s.keep_out_margin_m ?? 10 };
  const keepOut = (m.keep_out ?? []).map((z) => ({ id: z.id, area: z.area }));
  return JSON.stringify([vehicles, m.tasks, settings, m.payloads ?? null, keepOut, m.depth?.soundings ?? []]);
}

/** What changed between the mission a plan was made for and the mission now, in words ([] : nothing). */
export function planChanges(planned: Mission, now: Mission): string[] {
  const out: string[] = [];
  const ids = (zs: KeepOutArea[] | null | undefined) => new Map((zs ?? []).map((z) => [z.id, JSON.stringify(z.area)]));
  const a = ids(planned.keep_out);
  const b = ids(now.keep_out);
  const added = [...b.keys()].filter((k) => !a.has(k));
  const removed = [...a.keys()].filter((k) => !b.has(k));
  const edited = [...b.keys()].filter((k) => a.has(k) && a.get(k) !== b.get(k));
  if (added.length) out.push(`keep-out area${added.length > 1 ? 's' : ''} ${added.join(', ')} added`);
  if (removed.length) out.push(`keep-out area${removed.length > 1 ? 's' : ''} ${removed.join(', ')} deleted`);
  if (edited.length) out.push(`keep-out area${edited.length > 1 ? 's' : ''} ${edited.join(', ')} changed`);
  if (JSON.stringify(planned.depth?.soundings ?? []) !== JSON.stringify(now.depth?.soundings ?? [])) out.push('the depth changed');
  if (JSON.stringify(planned.tasks) !== JSON.stringify(now.tasks)) out.push('the tasks changed');
  const fleet = (m: Mission) => JSON.parse(planningKey(m))[0] as unknown;
  if (JSON.stringify(fleet(planned)) !== JSON.stringify(fleet(now))) out.push('the fleet changed');
  if (!out.length && planningKey(planned) !== planningKey(now)) out.push('the settings changed');
  return out;
}

// ---- what the chart tools are asked ----

/** The part of the mission the chart's answer depends on: a new request only when it changes. */
export function chartKey(m: Mission): string {
  return JSON.stringify([m.vehicles, m.tasks, m.payloads ?? null, m.keep_out ?? [], m.depth ?? null, m.settings?.keep_out_margin_m ?? null]);
}

/** Whether the mission has soundings enough for depth (the server says for sure). */
export function hasSoundings(m: Mission): boolean {
  return (m.depth?.soundings?.length ?? 0) >= 3;
}

/** The least mission that answers a depth question: the fleet (the frame) and the soundings. */
export function depthProbeMission(m: Mission): Mission {
  return { name: m.name || 'depth', vehicles: m.vehicles, tasks: [], depth: m.depth ?? null };
}

/** The chart's warnings about one task or vehicle. */
export function warningsFor(chart: ChartView | null, id: string): ChartWarning[] {
  if (!chart) return [];
  return chart.warnings.filter((w) => w.task === id || (!w.task && w.vehicle === id));
}

// ---- keep-out areas ----

export function keepOutIds(m: Pick<Mission, 'keep_out'>): Set<string> {
  return new Set((m.keep_out ?? []).map((z) => z.id.toLowerCase()));
}

export function nextKeepOutId(m: Pick<Mission, 'keep_out'>): string {
  return nextId('keep-out', keepOutIds(m));
}

/** Imported areas added to the mission's, renamed where an id is already taken. */
export function mergeKeepOut(existing: KeepOutArea[] | null | undefined, incoming: KeepOutArea[]): KeepOutArea[] {
  const out = [...(existing ?? [])];
  const taken = new Set(out.map((z) => z.id.toLowerCase()));
  for (const z of incoming) {
    const id = taken.has(z.id.toLowerCase()) ? nextId(z.id, taken) : z.id;
    taken.add(id.toLowerCase());
    out.push({ ...z, id });
  }
  return out;
}

/** The polygons of a keep-out area, each its rings. */
export function keepOutPolygons(z: KeepOutArea): LonLat[][][] {
  const a = z.area;
  return (a.type === 'Polygon' ? [a.coordinates] : a.coordinates) as LonLat[][][];
}

// ---- depth files ----

/** The depth format of a file, by its name: a DUNE bathymetry ini, XYZ / CSV soundings, a grid. */
export function depthFormatOf(filename: string): DepthFormat | null {
  const n = filename.toLowerCase();
  if (n.endsWith('.ini')) return 'dune';
  if (/\.(xyz|csv|txt|dat|asc)$/.test(n)) return 'xyz';
  if (/\.(tif|tiff|geotiff|nc|nc4)$/.test(n)) return 'grid';
  return null;
}
