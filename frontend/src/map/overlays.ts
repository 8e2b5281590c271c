// Operator chart layers: GeoJSON files imported as overlays (kept in this browser).
import type { FeatureCollection } from 'geojson';
import { Emitter } from '../lib/emitter';
import { h, pickFile, reportError, toast } from '../ui';
import L from './leaflet';

interface Overlay {
  id: string;
  name: string;
  layer: L.GeoJSON;
  visible: boolean;
  data: unknown;
}

const KEY = 'pierside.charts';
const STYLE: L.PathOptions = { color: '#8e24aa', weight: 2.5, opacity: 0.9, fillColor: '#8e24aa', fillOpacity: 0.08 };

export class ChartOverlays {
  readonly events = new Emitter<{ change: null }>();
  private list: Overlay[] = [];

  constructor(private readonly map: L.Map) {
    try {
      const saved = JSON.parse(localStorage.getItem(KEY) ?? '[]') as { name: string; data: unknown; visible?: boolean }[];
      for (const s of saved) this.add(s.name, s.data, s.visible !== false, false);
    } catch {
      /* nothing stored */
    }
  }

  get overlays(): readonly Overlay[] {
    return this.list;
  }

  private persist(): void {
    try {
      const text = JSON.stringify(this.list.map((o) => ({ name: o.name, data: o.data, visible: o.visible })));
      if (text.length < 4_000_000) localStorage.setItem(KEY, text);
    } catch {
      toast('The chart layer is too large to keep across reloads; it stays until the page is closed.', 'warn');
    }
  }

  add(name: string, data: unknown, visible = true, persist = true): boolean {
    let layer: L.GeoJSON;
    try {
      layer = L.geoJSON(data as FeatureCollection, {
        pane: 'charts',
        style: () => STYLE,
        interactive: true,
        pointToLayer: (_f, ll) => L.circleMarker(ll, { pane: 'charts', radius: 5, color: '#8e24aa', weight: 2, fillOpacity: 0.6 }),
        onEachFeature: (f, l) => {
          const p = f.properties as Record<string, unknown> | null;
          const label = p && (p.name ?? p.NAME ?? p.label ?? p.OBJNAM ?? p.id);
          if (label != null) l.bindTooltip(String(label), { sticky: true });
        },
      } as L.GeoJSONOptions);
    } catch (e) {
      reportError(e, `Reading ${name}`);
      return false;
    }
    const o: Overlay = { id: `chart-${Date.now()}-${this.list.length}`, name, layer, visible, data };
    if (visible) layer.addTo(this.map);
    this.list.push(o);
    if (persist) this.persist();
    this.events.emit('change', null);
    return true;
  }

  async importFile(): Promise<void> {
    const f = await pickFile('.geojson,.json,application/geo+json,application/json', 'import-chart-file');
    if (!f) return;
    try {
      const data = JSON.parse(f.text) as unknown;
      if (this.add(f.name, data)) {
        const o = this.list[this.list.length - 1];
        const b = o.layer.getBounds();
        if (b.isValid()) this.map.fitBounds(b, { maxZoom: 16 });
        toast(`Chart layer ${f.name} added.`, 'ok', 2500);
      }
    } catch (e) {
      reportError(e, `Reading ${f.name}`);
    }
  }

  toggle(id: string, visible: boolean): void {
    const o = this.list.find((x) => x.id === id);
    if (!o) return;
    o.visible = visible;
    if (visible) o.layer.addTo(this.map);
    else o.layer.remove();
    this.persist();
    this.events.emit('change', null);
  }

  remove(id: string): void {
    const o = this.list.find((x) => x.id === id);
    if (!o) return;
    o.layer.remove();
    this.list = this.list.filter((x) => x !== o);
    this.persist();
    this.events.emit('change', null);
  }
}

/** The layer list shown in the left column. */
export function chartPanel(charts: ChartOverlays, extra: { label: string; testid: string; checked: boolean; onChange: (v: boolean) => void }[]): HTMLElement {
  const box = h('div', { class: 'layers', 'data-testid': 'layers' });
  const render = () => {
    box.replaceChildren();
    for (const x of extra) {
      const cb = h('input', { type: 'checkbox', checked: x.checked, 'data-testid': x.testid }) as HTMLInputElement;
      cb.addEventListener('change', () => {
        x.checked = cb.checked;
        x.onChange(cb.checked);
      });
      box.append(h('label', { class: 'toggle' }, cb, x.label));
    }
    for (const o of charts.overlays) {
      const cb = h('input', { type: 'checkbox', checked: o.visible, 'data-testid': `chart-toggle-${o.name}` }) as HTMLInputElement;
      cb.addEventListener('change', () => charts.toggle(o.id, cb.checked));
      const rm = h('button', { class: 'btn btn-small', type: 'button', title: 'Remove layer' }, '✕');
      rm.addEventListener('click', () => charts.remove(o.id));
      box.append(h('div', { class: 'layer-row' }, h('label', { class: 'toggle' }, cb, o.name), rm));
    }
  };
  charts.events.on('change', render);
  render();
  return box;
}
