// The mission's chart on the map (contract v1.2): the depth layer (bands shaded by depth, with a
// legend), the keep-out areas (hatched red, their reason in a tooltip, drawn and edited with geoman
// like the tasks: every change an undoable edit, and the plan stale), the chart's warnings where
// they are, and the depth under the pointer.
import { api } from '../api/client';
import type { ChartView, KeepOutArea, LonLat } from '../api/models';
import { bandColor, bandLabel, depthProbeMission, depthWords, keepOutPolygons, nextKeepOutId } from '../lib/chart';
import { closeRing } from '../lib/geo';
import { escapeHtml } from '../lib/format';
import { store } from '../state';
import { h, promptDialog, toast } from '../ui';
import L from './geoman';
import { cursorDepthEl } from './mapview';

export const KEEPOUT_STYLE: L.PathOptions = { color: '#b71c1c', weight: 2.5, opacity: 0.95, fillColor: '#3b0a0a', fillOpacity: 0.3, className: 'keepout-area' };
const EDIT_OPTS = { allowSelfIntersection: false, snappable: true, snapDistance: 12 } as const;
const HATCH_ID = 'pierside-keepout-hatch';

/** The hatch keep-out areas are filled with (one SVG pattern for the page; CSS points the areas at it). */
function installHatch(): void {
  if (document.getElementById(HATCH_ID)) return;
  const ns = 'http://www.w3.org/2000/svg';
  const svg = document.createElementNS(ns, 'svg');
  svg.setAttribute('width', '0');
  svg.setAttribute('height', '0');
  svg.setAttribute('aria-hidden', 'true');
  svg.style.position = 'absolute';
  svg.innerHTML = `<defs><pattern id="${HATCH_ID}" patternUnits="userSpaceOnUse" width="9" height="9" patternTransform="rotate(45)"><rect width="9" height="9" fill="#2a0606" fill-opacity="0.32"/><rect width="3.2" height="9" fill="#c62828" fill-opacity="0.85"/></pattern></defs>`;
  document.body.append(svg);
}

// ---- depth ----

export class DepthLayer {
  private group = L.layerGroup();
  private legend: HTMLElement;
  visible = true;

  constructor(private readonly map: L.Map) {
    const pane = map.getPane('depth');
    if (pane) pane.style.pointerEvents = 'none';
    this.legend = h('div', { class: 'depth-legend leaflet-bar', 'data-testid': 'depth-legend', hidden: true });
    const Legend = L.Control.extend({ onAdd: () => this.legend });
    new Legend({ position: 'bottomleft' }).addTo(map);
    L.DomEvent.disableClickPropagation(this.legend);
    this.group.addTo(map);
    store.events.on('chart', (c) => this.draw(c));
    this.draw(store.chart);
  }

  private draw(c: ChartView | null): void {
    this.group.clearLayers();
    const el = this.map.getContainer();
    el.dataset.depthBands = String(c?.known ? c.bands.length : 0);
    this.legend.replaceChildren();
    if (!c?.known) {
      this.legend.hidden = true;
      return;
    }
    for (const b of c.bands) {
      const color = bandColor(b);
      const layer = L.geoJSON(
        { type: 'Feature', properties: {}, geometry: b.area } as GeoJSON.Feature,
        { pane: 'depth', interactive: false, style: () => ({ stroke: true, color, weight: 0.6, opacity: 0.8, fillColor: color, fillOpacity: 0.62, className: 'depth-band' }) } as L.GeoJSONOptions,
      );
      this.group.addLayer(layer);
    }
    if (c.hull) {
      this.group.addLayer(L.geoJSON(c.hull as GeoJSON.Polygon, { pane: 'depth', interactive: false, style: () => ({ color: '#0d3470', weight: 1.2, dashArray: '4 5', fill: false, className: 'depth-hull' }) } as L.GeoJSONOptions));
    }
    this.legend.title = `${c.soundings.toLocaleString('en')} soundings${c.source ? ` · ${c.source}` : ''}`;
    this.legend.append(
      h('div', { class: 'legend-title' }, 'Depth, m'),
      h(
        'div',
        { class: 'legend-rows' },
        c.bands.map((b) => h('div', { class: 'legend-row', 'data-testid': 'depth-legend-row' }, h('span', { class: 'legend-swatch', style: `background:${bandColor(b)}` }), bandLabel(b).replace(' m', ''))),
      ),
      h('div', { class: 'legend-row' }, h('span', { class: 'legend-swatch legend-keepout' }), 'keep out'),
      h('div', { class: 'legend-note muted' }, 'unknown outside the dashed line'),
    );
    this.legend.hidden = !this.visible;
  }

  setVisible(v: boolean): void {
    this.visible = v;
    if (v) this.group.addTo(this.map);
    else this.group.remove();
    this.legend.hidden = !v || !store.chart?.known;
  }
}

/** The depth under the pointer, from POST /api/tools/depth: one question out at a time, the latest
 * position asked next, at most every 150 ms. */
export function installDepthReadout(map: L.Map): void {
  const el = cursorDepthEl();
  if (!el) return;
  let latest: LonLat | null = null;
  let asked: string | null = null;
  let busy = false;
  let timer: number | null = null;
  let last = 0;
  const show = () => {
    el.hidden = !store.chart?.known;
  };
  const ask = async () => {
    timer = null;
    if (!latest || busy || !store.chart?.known) return;
    const p = latest;
    const key = `${p[0].toFixed(6)},${p[1].toFixed(6)}`;
    if (key === asked) return;
    busy = true;
    asked = key;
    last = performance.now();
    try {
      const r = await api.depth({ mission: depthProbeMission(store.mission), points: [p] });
      el.textContent = depthWords(r.depths[0]);
      el.dataset.depth = r.depths[0] === null ? '' : String(r.depths[0]);
      el.dataset.lon = String(p[0]);
      el.dataset.lat = String(p[1]);
    } catch {
      el.textContent = 'depth unknown';
      el.dataset.depth = '';
    } finally {
      busy = false;
    }
    if (latest !== p) schedule();
  };
  const schedule = () => {
    if (timer !== null || busy) return;
    timer = window.setTimeout(() => void ask(), Math.max(0, 150 - (performance.now() - last)));
  };
  map.getContainer().addEventListener('mousemove', (e: MouseEvent) => {
    if (!store.chart?.known) return;
    const { lat, lng } = map.mouseEventToLatLng(e);
    latest = [lng, lat];
    schedule();
  });
  store.events.on('chart', () => {
    asked = null;
    show();
  });
  show();
}

// ---- keep-out areas ----

type KeepOutPolygon = L.Polygon & { _areaJson?: string; _keepOutId?: string };

function latLngsOf(z: KeepOutArea): L.LatLng[][][] {
  return keepOutPolygons(z).map((rings) => rings.map((r) => r.slice(0, r.length > 1 ? -1 : undefined).map((p) => L.latLng(p[1], p[0]))));
}

/** The layer's shape as a mission area (a Polygon, or a MultiPolygon for several parts). */
function areaOf(layer: L.Polygon): KeepOutArea['area'] | null {
  const raw = layer.getLatLngs() as unknown;
  const depth = (x: unknown): number => (Array.isArray(x) ? 1 + depth(x[0]) : 0);
  const ringOf = (r: L.LatLng[]) => closeRing(r.map((ll) => [ll.lng, ll.lat] as LonLat));
  const d = depth(raw);
  const polys: LonLat[][][] = d === 1 ? [[ringOf(raw as L.LatLng[])]] : d === 2 ? [(raw as L.LatLng[][]).map(ringOf)] : (raw as L.LatLng[][][]).map((p) => p.map(ringOf));
  const kept = polys.filter((p) => p[0] && p[0].length >= 4);
  if (!kept.length) return null;
  return kept.length === 1 ? { type: 'Polygon', coordinates: kept[0] } : { type: 'MultiPolygon', coordinates: kept };
}

export class KeepOutLayer {
  private layers = new Map<string, KeepOutPolygon>();
  private group = L.featureGroup();
  private pending = new Map<string, number>();
  visible = true;

  constructor(private readonly map: L.Map) {
    installHatch();
    this.group.addTo(map);
    map.on('pm:create', (e) => {
      const ev = e as unknown as { shape: string; layer: L.Layer };
      if (ev.shape === 'KeepOut') void this.onCreate(ev.layer as L.Polygon);
    });
    store.events.on('mission', () => this.sync());
    store.events.on('drawMode', () => this.enableForMode());
    this.sync();
  }

  private async onCreate(layer: L.Polygon): Promise<void> {
    this.map.removeLayer(layer);
    const area = areaOf(layer);
    if (!area || area.type !== 'Polygon') {
      toast('A keep-out area needs at least three corners.', 'warn');
      return;
    }
    const reason = await promptDialog('Why may no vehicle go there? (land, a pier, divers, a shipping lane…)', {
      value: 'closed to the vehicles',
      okLabel: 'Add keep-out area',
      label: 'Reason',
      maxLength: 200,
    });
    if (reason === null) {
      toast('No keep-out area added.', 'info', 1500);
      return;
    }
    const id = nextKeepOutId(store.mission);
    const z: KeepOutArea = { id, reason: reason.trim(), area };
    if (store.editMission(`add keep-out area ${id}`, (m) => (m.keep_out = [...(m.keep_out ?? []), z]))) {
      toast(`Added keep-out area ${id}${z.reason ? ` (${z.reason})` : ''}. The plan must be made again.`, 'ok', 2500);
    }
  }

  // a click on a keep-out area is a click on the map too (a contact, a corner or a depot placed
  // there: the chart's warnings then say what is wrong with it)
  private makeLayer(z: KeepOutArea): KeepOutPolygon {
    const layer = L.polygon(latLngsOf(z), { ...KEEPOUT_STYLE, pane: 'keepout', pmIgnore: false, bubblingMouseEvents: true } as L.PolylineOptions) as KeepOutPolygon;
    const id = z.id;
    layer._keepOutId = id;
    layer._areaJson = JSON.stringify(z.area);
    layer.bindTooltip(() => this.tooltip(id), { sticky: true, direction: 'top', className: 'keepout-tooltip' });
    layer.on('pm:edit', () => this.scheduleCommit(id));
    layer.on('pm:dragend', () => this.scheduleCommit(id));
    layer.on('pm:remove', () => {
      this.layers.delete(id);
      store.editMission(`delete keep-out area ${id}`, (m) => {
        m.keep_out = (m.keep_out ?? []).filter((x) => x.id !== id);
      });
    });
    layer.on('add', () => this.mark(layer));
    return layer;
  }

  private mark(layer: KeepOutPolygon): void {
    const el = layer.getElement();
    if (el && layer._keepOutId) {
      el.setAttribute('data-testid', `keepout-area-${layer._keepOutId}`);
      el.classList.add('keepout-area');
    }
  }

  private tooltip(id: string): string {
    const z = store.mission.keep_out?.find((x) => x.id === id);
    return `<b>keep out: ${escapeHtml(id)}</b>${z?.reason ? `<br>${escapeHtml(z.reason)}` : ''}`;
  }

  private scheduleCommit(id: string): void {
    const old = this.pending.get(id);
    if (old) window.clearTimeout(old);
    this.pending.set(id, window.setTimeout(() => {
      this.pending.delete(id);
      const layer = this.layers.get(id);
      if (!layer) return;
      const area = areaOf(layer);
      if (!area) return;
      layer._areaJson = JSON.stringify(area);
      store.editMission(`edit keep-out area ${id}`, (m) => {
        const z = m.keep_out?.find((x) => x.id === id);
        if (z) z.area = area;
      });
    }, 40));
  }

  private sync(): void {
    const zones = store.mission.keep_out ?? [];
    const ids = new Set(zones.map((z) => z.id));
    for (const [id, layer] of this.layers) {
      if (!ids.has(id)) {
        this.group.removeLayer(layer);
        this.layers.delete(id);
      }
    }
    for (const z of zones) {
      const json = JSON.stringify(z.area);
      const layer = this.layers.get(z.id);
      if (!layer) {
        const l = this.makeLayer(z);
        this.layers.set(z.id, l);
        this.group.addLayer(l);
        this.enableOne(l);
      } else if (layer._areaJson !== json) {
        // undo, redo, an import: the layer takes the mission's shape
        const editing = layer.pm?.enabled?.();
        if (editing) layer.pm.disable();
        layer.setLatLngs(latLngsOf(z));
        layer._areaJson = json;
        if (editing) this.enableOne(layer);
      }
    }
    this.map.getContainer().dataset.keepOut = String(this.layers.size);
  }

  private enableOne(layer: KeepOutPolygon): void {
    if (store.drawMode === 'edit' && layer.pm && !layer.pm.enabled()) layer.pm.enable(EDIT_OPTS as L.PM.EditModeOptions);
  }

  private enableForMode(): void {
    for (const l of this.layers.values()) this.enableOne(l);
  }

  zoomTo(id: string): void {
    const l = this.layers.get(id);
    if (l) this.map.fitBounds(l.getBounds(), { maxZoom: 17, padding: [40, 40] });
  }

  setVisible(v: boolean): void {
    this.visible = v;
    if (v) this.group.addTo(this.map);
    else this.group.remove();
  }
}

// ---- warnings ----

/** The chart's warnings where they are: a ⚠ pin with the words, on the task or vehicle concerned. */
export class WarningLayer {
  private group = L.layerGroup();

  constructor(private readonly map: L.Map) {
    this.group.addTo(map);
    store.events.on('chart', (c) => this.draw(c));
  }

  private draw(c: ChartView | null): void {
    this.group.clearLayers();
    for (const w of c?.warnings ?? []) {
      if (!w.at) continue;
      const who = w.task ?? w.vehicle ?? 'mission';
      const icon = L.divIcon({
        className: `chart-warning-marker warning-${w.kind}`,
        html: `<div class="chart-warning-pin" data-testid="chart-warning-${escapeHtml(who)}">⚠</div>`,
        iconSize: [24, 24],
        iconAnchor: [12, 30],
      });
      const m = L.marker([w.at[1], w.at[0]], { icon, pane: 'warnings', keyboard: false, interactive: true });
      m.bindTooltip(escapeHtml(w.message), { direction: 'top', className: 'warning-tooltip' });
      this.group.addLayer(m);
    }
    this.map.getContainer().dataset.chartWarnings = String(c?.warnings.length ?? 0);
  }
}
