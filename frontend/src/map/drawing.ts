// Survey areas (polygons, rectangles) and contacts (points) on the map, drawn and edited with
// geoman, kept in step with the mission's tasks: every geoman change becomes an undoable edit.
import type { LonLat, Task } from '../api/models';
import { payloadColor } from '../lib/colors';
import { closeRing, nextId, roundLonLat, sameGeometry, uncoveredTasks, usedIds } from '../lib/geo';
import { escapeHtml } from '../lib/format';
import { KEEPOUT_STYLE } from './chart';
import { store } from '../state';
import { toast } from '../ui';
import L from './geoman';

export type DrawMode = 'polygon' | 'rectangle' | 'point' | 'keepout' | 'edit' | 'drag' | 'remove' | null;

// a contact: a marker with its id label, or (a large mission) a ring on the canvas
type TaskLayer = L.Polygon | L.Marker | L.CircleMarker;
type PointLayer = L.Marker | L.CircleMarker;

// Above this many tasks the areas and contacts go on a canvas: one SVG path and one four-element
// marker per task (1,000 on a large mission) made opening it, every layout of the page and every
// pan or zoom slow. Smaller missions keep their elements, with their test ids (task-area-ID,
// task-marker-ID) and classes, and the contacts their id labels.
export const CANVAS_TASKS = 200;

const isPoint = (l: TaskLayer): l is PointLayer => l instanceof L.Marker || l instanceof L.CircleMarker;

const EDIT_OPTS = { allowSelfIntersection: false, snappable: true, snapDistance: 12 } as const;

function contactIcon(id: string, color: string, cls: string): L.DivIcon {
  return L.divIcon({
    className: `contact-marker ${cls}`,
    html: `<div class="contact-dot" data-testid="task-marker-${id}" style="border-color:${color}"><span style="background:${color}"></span></div><div class="contact-label">${id}</div>`,
    iconSize: [26, 26],
    iconAnchor: [13, 13],
  });
}

function latLngsToRing(latlngs: L.LatLng[]): LonLat[] {
  return closeRing(latlngs.map((ll) => [ll.lng, ll.lat] as LonLat));
}

function polygonRings(layer: L.Polygon): LonLat[][] {
  const ll = layer.getLatLngs() as L.LatLng[][] | L.LatLng[];
  const rings = (Array.isArray(ll[0]) ? (ll as L.LatLng[][]) : [ll as L.LatLng[]]).map(latLngsToRing);
  return rings;
}

function ringsToLatLngs(rings: LonLat[][]): L.LatLng[][] {
  return rings.map((r) => r.slice(0, r.length > 1 ? -1 : undefined).map((p) => L.latLng(p[1], p[0])));
}

export class DrawingLayer {
  private layers = new Map<string, TaskLayer>();
  private group: L.FeatureGroup;
  mode: DrawMode = null;
  private pendingCommit = new Map<string, number>();
  private canvas = L.canvas({ padding: 0.3 });
  /** whether the task layers are on the canvas (a mission of more than CANVAS_TASKS tasks) */
  private onCanvas = false;
  /** ids of tasks the current plan's diagnosis calls infeasible */
  infeasible = new Set<string>();
  /** task id -> the chart's warnings about it (in a keep-out area, too shallow, mostly out of reach) */
  warned = new Map<string, string[]>();

  constructor(private readonly map: L.Map) {
    this.group = L.featureGroup().addTo(map);
    map.pm.setGlobalOptions({
      ...EDIT_OPTS,
      pinning: false,
      markerStyle: { icon: contactIcon('new', '#111', 'drawing') },
      templineStyle: { color: '#111', weight: 3 },
      hintlineStyle: { color: '#111', weight: 3, dashArray: '6 6' },
      pathOptions: { color: '#111', weight: 4, fillOpacity: 0.15 },
      // drawn shapes are replaced by the task layer on create
      layerGroup: undefined,
    } as L.PM.GlobalOptions);
    // keep-out areas are drawn as polygons of their own kind (map/chart.ts takes them)
    if (!map.pm.Draw.KeepOut) map.pm.Draw.createNewDrawInstance('KeepOut', 'Polygon');
    map.on('pm:create', (e) => this.onCreate(e as unknown as { shape: string; layer: L.Layer }));
    map.on('pm:drawend', () => {
      if (this.mode === 'polygon' || this.mode === 'rectangle' || this.mode === 'point' || this.mode === 'keepout') this.setMode(null, true);
    });
    store.events.on('chart', (c) => {
      this.warned = new Map();
      for (const w of c?.warnings ?? []) if (w.task) this.warned.set(w.task, [...(this.warned.get(w.task) ?? []), w.message]);
      this.restyle();
    });
    store.events.on('mission', () => this.sync());
    store.events.on('selection', () => this.restyle());
    store.events.on('role', () => {
      if (store.readOnly) this.setMode(null);
    });
    store.events.on('plan', (p) => {
      this.infeasible = new Set(p && p.status !== 'solved' ? p.diagnosis?.infeasible_tasks ?? [] : []);
      this.restyle();
    });
    this.sync();
  }

  // ---- modes ----

  setMode(mode: DrawMode, fromGeoman = false): void {
    if (mode && store.readOnly) {
      toast('Read-only: log in with the operator token to draw.', 'warn');
      return;
    }
    const pm = this.map.pm;
    if (!fromGeoman && pm.globalDrawModeEnabled()) pm.disableDraw();
    if (pm.globalEditModeEnabled() && mode !== 'edit') pm.disableGlobalEditMode();
    if (pm.globalDragModeEnabled() && mode !== 'drag') pm.disableGlobalDragMode();
    if (pm.globalRemovalModeEnabled() && mode !== 'remove') pm.disableGlobalRemovalMode();
    if (mode === this.mode && mode !== null && !fromGeoman) mode = null; // toggle off
    this.mode = mode;
    switch (mode) {
      case 'polygon':
        pm.enableDraw('Polygon', { ...EDIT_OPTS, finishOn: null, continueDrawing: false, pathOptions: { color: '#111', weight: 4, fillOpacity: 0.15 } } as L.PM.DrawModeOptions);
        break;
      case 'rectangle':
        pm.enableDraw('Rectangle', { continueDrawing: false, pathOptions: { color: '#111', weight: 4, fillOpacity: 0.15 } } as L.PM.DrawModeOptions);
        break;
      case 'keepout':
        pm.enableDraw('KeepOut', { ...EDIT_OPTS, finishOn: null, continueDrawing: false, pathOptions: { ...KEEPOUT_STYLE, className: 'keepout-drawing' }, templineStyle: { color: '#b71c1c', weight: 3 }, hintlineStyle: { color: '#b71c1c', weight: 3, dashArray: '6 6' } } as L.PM.DrawModeOptions);
        break;
      case 'point':
        pm.enableDraw('Marker', { continueDrawing: false, markerStyle: { icon: contactIcon('new', '#111', 'drawing') } } as L.PM.DrawModeOptions);
        break;
      case 'edit':
        if (!pm.globalEditModeEnabled()) pm.enableGlobalEditMode(EDIT_OPTS as L.PM.EditModeOptions);
        break;
      case 'drag':
        if (!pm.globalDragModeEnabled()) pm.enableGlobalDragMode();
        break;
      case 'remove':
        if (!pm.globalRemovalModeEnabled()) pm.enableGlobalRemovalMode();
        break;
      default:
        break;
    }
    this.map.getContainer().dataset.drawMode = mode ?? '';
    store.setDrawMode(mode);
  }

  // ---- geoman -> mission ----

  private onCreate(e: { shape: string; layer: L.Layer }): void {
    if (e.shape === 'KeepOut') return; // a keep-out area, not a task
    const layer = e.layer;
    this.map.removeLayer(layer);
    const used = usedIds(store.mission);
    const payload = this.defaultPayload();
    let task: Task | null = null;
    if (e.shape === 'Polygon' || e.shape === 'Rectangle') {
      const rings = polygonRings(layer as L.Polygon);
      if (rings[0].length < 4) {
        toast('An area needs at least three corners.', 'warn');
        return;
      }
      task = { id: nextId('area', used), type: 'survey', payload, area: { type: 'Polygon', coordinates: [rings[0]] } };
    } else if (e.shape === 'Marker') {
      const ll = (layer as L.Marker).getLatLng();
      task = { id: nextId('contact', used), type: 'sample', payload: this.defaultPayload('sample'), point: roundLonLat([ll.lng, ll.lat]) };
    }
    if (!task) return;
    const t = task;
    if (store.editMission(`add ${t.id}`, (m) => m.tasks.push(t))) {
      store.select(t.id);
      toast(`Added ${t.type === 'survey' ? 'survey area' : 'contact'} ${t.id} (${t.payload}).`, 'ok', 2000);
    }
  }

  /** The payload a new task gets: the last one used for that kind of task, else one the fleet carries. */
  private defaultPayload(kind: 'survey' | 'sample' = 'survey'): string {
    const m = store.mission;
    const same = [...m.tasks].reverse().find((t) => t.type === kind);
    if (same) return same.payload;
    const carried = new Set(m.vehicles.filter((v) => v.available !== false).flatMap((v) => v.payloads));
    const prefs = kind === 'survey' ? ['sidescan', 'multibeam', 'edgetech', 'camera', 'ctd'] : ['camera', 'ctd', 'sidescan', 'multibeam', 'edgetech'];
    return prefs.find((p) => carried.has(p)) ?? [...carried][0] ?? prefs[0];
  }

  private scheduleCommit(id: string): void {
    const old = this.pendingCommit.get(id);
    if (old) window.clearTimeout(old);
    this.pendingCommit.set(
      id,
      window.setTimeout(() => {
        this.pendingCommit.delete(id);
        this.commitGeometry(id);
      }, 40),
    );
  }

  private commitGeometry(id: string): void {
    const layer = this.layers.get(id);
    const task = store.mission.tasks.find((t) => t.id === id);
    if (!layer || !task) return;
    if (task.type === 'survey' && layer instanceof L.Polygon) {
      const rings = polygonRings(layer);
      if (rings[0].length < 4) return;
      store.editMission(`edit ${id}`, (m) => {
        const t = m.tasks.find((x) => x.id === id);
        if (t && t.type === 'survey') t.area = { type: 'Polygon', coordinates: rings };
      });
    } else if (task.type === 'sample' && isPoint(layer)) {
      const ll = layer.getLatLng();
      store.editMission(`move ${id}`, (m) => {
        const t = m.tasks.find((x) => x.id === id);
        if (t && t.type === 'sample') t.point = roundLonLat([ll.lng, ll.lat]);
      });
    }
  }

  // ---- mission -> layers ----

  private makeLayer(t: Task): TaskLayer {
    let layer: TaskLayer;
    if (t.type === 'survey') {
      layer = L.polygon(ringsToLatLngs(t.area.coordinates), { pmIgnore: false, weight: 4, fillOpacity: 0.18, bubblingMouseEvents: false, ...(this.onCanvas ? { renderer: this.canvas } : {}) } as L.PolylineOptions);
    } else if (this.onCanvas) {
      layer = L.circleMarker([t.point[1], t.point[0]], { pmIgnore: false, renderer: this.canvas, radius: 9, weight: 4, bubblingMouseEvents: false } as L.CircleMarkerOptions);
    } else {
      layer = L.marker([t.point[1], t.point[0]], { pmIgnore: false, icon: contactIcon(t.id, payloadColor(t.payload), ''), bubblingMouseEvents: false, keyboard: false } as L.MarkerOptions);
    }
    const id = t.id;
    layer.on('click', (ev: L.LeafletMouseEvent) => {
      if (this.mode === 'remove') return;
      L.DomEvent.stopPropagation(ev);
      store.select(id);
    });
    layer.on('pm:edit', () => this.scheduleCommit(id));
    layer.on('pm:dragend', () => this.scheduleCommit(id));
    layer.on('pm:remove', () => {
      this.layers.delete(id);
      store.editMission(`delete ${id}`, (m) => {
        m.tasks = m.tasks.filter((x) => x.id !== id);
      });
    });
    layer.bindTooltip(() => this.tooltip(id), { sticky: true, direction: 'top', className: 'task-tooltip' });
    (layer as TaskLayer & { _taskId?: string; _task?: Task })._task = JSON.parse(JSON.stringify(t)) as Task;
    return layer;
  }

  private tooltip(id: string): string {
    const t = store.mission.tasks.find((x) => x.id === id);
    if (!t) return id;
    const warn = (this.warned.get(id) ?? []).map((w) => `<br>⚠ ${escapeHtml(w)}`).join('');
    return `<b>${id}</b> · ${t.type === 'survey' ? 'survey area' : 'contact'} · ${t.payload}${warn}`;
  }

  private sync(): void {
    const tasks = store.mission.tasks;
    const canvas = tasks.length > CANVAS_TASKS;
    if (canvas !== this.onCanvas) {
      // the other renderer: every layer is made again
      this.group.clearLayers();
      this.layers.clear();
      this.onCanvas = canvas;
    }
    const el = this.map.getContainer();
    el.dataset.taskRenderer = canvas ? 'canvas' : 'svg';
    const ids = new Set(tasks.map((t) => t.id));
    let added = false;
    for (const [id, layer] of this.layers) {
      if (!ids.has(id)) {
        this.group.removeLayer(layer);
        this.layers.delete(id);
      }
    }
    for (const t of tasks) {
      const layer = this.layers.get(t.id) as (TaskLayer & { _task?: Task }) | undefined;
      if (!layer) {
        const l = this.makeLayer(t);
        this.layers.set(t.id, l);
        this.group.addLayer(l);
        this.enableForMode(l);
        added = true;
        continue;
      }
      const shown = layer._task;
      if (shown && shown.type !== t.type) {
        this.group.removeLayer(layer);
        const l = this.makeLayer(t);
        this.layers.set(t.id, l);
        this.group.addLayer(l);
        this.enableForMode(l);
        added = true;
        continue;
      }
      if (shown && !sameGeometry(shown, t) && !this.layerMatches(layer, t)) {
        // undo/redo or a typed change: move the layer to the mission's geometry
        const wasEditing = layer.pm?.enabled?.();
        if (wasEditing) layer.pm.disable();
        if (t.type === 'survey' && layer instanceof L.Polygon) layer.setLatLngs(ringsToLatLngs(t.area.coordinates));
        if (t.type === 'sample' && isPoint(layer)) layer.setLatLng([t.point[1], t.point[0]]);
        if (wasEditing) this.enableForMode(layer);
      }
      layer._task = JSON.parse(JSON.stringify(t)) as Task;
    }
    // on the canvas, shapes are drawn in the order they were added: contacts go above the areas
    if (canvas && added) for (const l of this.layers.values()) if (l instanceof L.CircleMarker) l.bringToFront();
    // a mark for bench/console_draw.py: which mission's tasks are on the map, and how many
    el.dataset.tasksMission = store.missionId ?? '';
    el.dataset.tasksDrawn = String(this.layers.size);
    this.restyle();
  }

  private layerMatches(layer: TaskLayer, t: Task): boolean {
    if (t.type === 'survey' && layer instanceof L.Polygon) return JSON.stringify(polygonRings(layer)) === JSON.stringify(t.area.coordinates.map((r) => closeRing(r)));
    if (t.type === 'sample' && isPoint(layer)) {
      const p = roundLonLat([layer.getLatLng().lng, layer.getLatLng().lat]);
      return p[0] === roundLonLat(t.point)[0] && p[1] === roundLonLat(t.point)[1];
    }
    return false;
  }

  private enableForMode(layer: TaskLayer): void {
    if (this.mode === 'edit' && layer.pm) layer.pm.enable(EDIT_OPTS as L.PM.EditModeOptions);
  }

  restyle(): void {
    const uncovered = new Set(uncoveredTasks(store.mission));
    for (const t of store.mission.tasks) {
      const layer = this.layers.get(t.id);
      if (!layer) continue;
      const selected = store.selected === t.id;
      const bad = this.infeasible.has(t.id);
      const flagged = uncovered.has(t.id);
      const warned = this.warned.has(t.id);
      const color = bad ? '#d50000' : payloadColor(t.payload);
      if (layer instanceof L.CircleMarker) {
        const p = layer as L.CircleMarker & { _styleKey?: string };
        const key = `${color}|${selected}|${bad}|${flagged}|${warned}`;
        if (p._styleKey === key) continue;
        p._styleKey = key;
        layer.setStyle({ color, radius: selected ? 12 : 9, weight: selected ? 6 : 4, dashArray: bad || flagged || warned ? '5 4' : undefined, fillColor: bad ? '#ffebee' : warned ? '#ffe0b2' : '#ffffff', fillOpacity: 0.9 });
        if (selected) layer.bringToFront();
      } else if (layer instanceof L.Polygon) {
        // setStyle rewrites the SVG path's attributes: on a mission of hundreds of areas a selection
        // restyled them all; only the ones whose look changes are touched now
        const p = layer as L.Polygon & { _styleKey?: string };
        const key = `${color}|${selected}|${bad}|${flagged}|${warned}`;
        if (p._styleKey === key && (this.onCanvas || layer.getElement()?.getAttribute('data-testid'))) continue;
        p._styleKey = key;
        layer.setStyle({
          color,
          weight: selected ? 6 : bad || warned ? 5 : 4,
          dashArray: bad || flagged ? '10 7' : warned ? '3 6' : undefined,
          fillColor: color,
          fillOpacity: selected ? 0.3 : 0.16,
        });
        const el = layer.getElement();
        if (el) {
          el.setAttribute('data-testid', `task-area-${t.id}`);
          el.classList.toggle('task-infeasible', bad);
          el.classList.toggle('task-warned', warned);
          el.classList.toggle('task-selected', selected);
        }
      } else if (layer instanceof L.Marker) {
        const cls = [selected ? 'selected' : '', bad ? 'infeasible' : '', flagged ? 'flagged' : '', warned ? 'warned' : ''].join(' ');
        const key = `${t.id}|${color}|${cls}`;
        const m = layer as L.Marker & { _iconKey?: string };
        if (m._iconKey !== key) {
          m._iconKey = key;
          layer.setIcon(contactIcon(t.id, color, cls));
        }
      }
    }
  }

  zoomTo(id: string): void {
    const layer = this.layers.get(id);
    if (!layer) return;
    if (isPoint(layer)) this.map.setView(layer.getLatLng(), Math.max(this.map.getZoom(), 16));
    else this.map.fitBounds(layer.getBounds(), { maxZoom: 17, padding: [40, 40] });
  }

  fitAll(): void {
    if (this.group.getLayers().length) this.map.fitBounds(this.group.getBounds(), { maxZoom: 17, padding: [40, 40] });
  }
}

/** Deletes the selected task (Delete key / button). */
export function deleteSelected(): void {
  const id = store.selected;
  if (!id || !store.mission.tasks.some((t) => t.id === id)) {
    toast('Select a task first (click it on the map or in the list).', 'info', 2000);
    return;
  }
  store.editMission(`delete ${id}`, (m) => {
    m.tasks = m.tasks.filter((t) => t.id !== id);
  });
}
