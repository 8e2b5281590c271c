// Live per-task figures from POST /api/coverage (area, path length, line spacing, duration)
// and the coverage lines drawn faintly on the map.
import { ApiError, api } from './api/client';
import type { CoverageResult, Mission, SurveyTask } from './api/models';
import { Emitter } from './lib/emitter';
import { polygonAreaM2 } from './lib/geo';
import { JobQueue } from './lib/jobqueue';
import L from './map/leaflet';
import { store } from './state';

export interface CoverageEntry {
  key: string;
  pending: boolean;
  result: CoverageResult | null;
  error: string | null;
  speed_mps: number;
  /** area computed in the browser, shown until (or if) the server answers */
  localAreaM2: number;
}

/** The speed used for a task's estimate: the slowest available vehicle carrying its payload. */
export function estimateSpeed(m: Mission, payload: string): number {
  const speeds = m.vehicles.filter((v) => v.available !== false && v.payloads.includes(payload)).map((v) => v.speed_mps);
  if (!speeds.length) return Math.min(...m.vehicles.map((v) => v.speed_mps).filter((s) => s > 0), 1) || 1;
  return Math.min(...speeds);
}

// Estimates out at once: a mission of hundreds of survey areas would otherwise queue hundreds of
// requests in the browser's six connections, and the operator's own requests (a plan to show)
// behind them.
const MAX_IN_FLIGHT = 2;

/** After the next frame has been painted (or 1.5 s, in a hidden page that paints none). */
function afterPaint(): Promise<void> {
  return new Promise((resolve) => {
    const timer = window.setTimeout(resolve, 1500);
    requestAnimationFrame(() =>
      requestAnimationFrame(() => {
        window.clearTimeout(timer);
        resolve();
      }),
    );
  });
}

class CoverageService {
  readonly events = new Emitter<{ update: string }>();
  readonly entries = new Map<string, CoverageEntry>();
  private timers = new Map<string, number>();
  private aborts = new Map<string, AbortController>();
  private unavailable = false;
  private jobs = new JobQueue(MAX_IN_FLIGHT);

  /**
   * Starts no new estimate until `work` is done and painted: the plan the operator asked to see is
   * fetched and drawn first, without sharing the server (and the machine) with the estimates still
   * coming in for a large mission (hundreds, two at a time). Those already out finish; the rest follow.
   */
  whileHeld<T>(work: () => Promise<T>): Promise<T> {
    return this.jobs.whileHeld(work, afterPaint);
  }

  refresh(): void {
    const m = store.mission;
    const surveys = m.tasks.filter((t): t is SurveyTask => t.type === 'survey');
    const live = new Set(surveys.map((t) => t.id));
    for (const id of [...this.entries.keys()]) {
      if (!live.has(id)) {
        this.entries.delete(id);
        this.jobs.drop(id);
        this.aborts.get(id)?.abort();
        this.events.emit('update', id);
      }
    }
    const custom = m.payloads ?? undefined;
    for (const t of surveys) {
      const speed = estimateSpeed(m, t.payload);
      const spec = store.fullCatalogue(m)[t.payload];
      const key = JSON.stringify([t.area.coordinates, t.payload, speed, spec ?? null]);
      const cur = this.entries.get(t.id);
      if (cur && cur.key === key) continue;
      const entry: CoverageEntry = { key, pending: !this.unavailable, result: null, error: this.unavailable ? 'no coverage service on this server' : null, speed_mps: speed, localAreaM2: polygonAreaM2(t.area) };
      this.entries.set(t.id, entry);
      this.events.emit('update', t.id);
      if (this.unavailable) continue;
      const old = this.timers.get(t.id);
      if (old) window.clearTimeout(old);
      this.timers.set(
        t.id,
        window.setTimeout(() => {
          this.timers.delete(t.id);
          // by its turn the task may have changed again or gone: then nothing to ask
          this.jobs.add(t.id, async () => (this.entries.get(t.id) === entry ? this.fetch(t, entry, custom) : undefined));
        }, 250),
      );
    }
  }

  private async fetch(t: SurveyTask, entry: CoverageEntry, custom: Mission['payloads'] | undefined): Promise<void> {
    this.aborts.get(t.id)?.abort();
    const ctrl = new AbortController();
    this.aborts.set(t.id, ctrl);
    try {
      const body = { area: t.area, payload: t.payload, speed_mps: entry.speed_mps, ...(custom ? { payloads: custom } : {}) };
      entry.result = await api.coverage(body, ctrl.signal);
      entry.error = null;
    } catch (e) {
      if (e instanceof DOMException && e.name === 'AbortError') return;
      if (e instanceof ApiError && (e.status === 404 || e.status === 405)) {
        this.unavailable = true;
        entry.error = 'no coverage service on this server';
      } else entry.error = e instanceof ApiError ? e.detail : String(e);
    } finally {
      if (this.aborts.get(t.id) === ctrl) this.aborts.delete(t.id);
    }
    entry.pending = false;
    if (this.entries.get(t.id) === entry) this.events.emit('update', t.id);
  }
}

export const coverage = new CoverageService();

/** Faint coverage lines on the map, one polyline per survey task. */
export class CoverageLayer {
  private lines = new Map<string, L.Polyline>();
  private group = L.layerGroup();
  visible = true;

  constructor(private readonly map: L.Map) {
    this.group.addTo(map);
    coverage.events.on('update', (id) => this.draw(id));
  }

  private draw(id: string): void {
    const e = coverage.entries.get(id);
    const old = this.lines.get(id);
    if (old) {
      this.group.removeLayer(old);
      this.lines.delete(id);
    }
    if (!e?.result?.path?.length) return;
    const line = L.polyline(
      e.result.path.map((p) => [p[1], p[0]] as L.LatLngTuple),
      { pane: 'coverage', color: '#1d1d1d', weight: 1.5, opacity: 0.45, interactive: false, className: 'coverage-line' },
    );
    this.lines.set(id, line);
    this.group.addLayer(line);
  }

  setVisible(v: boolean): void {
    this.visible = v;
    if (v) this.group.addTo(this.map);
    else this.group.remove();
  }
}
