// Operator chart layers: GeoJSON files (kept in localStorage) and raster PMTiles archives such as
// a scanned nautical chart (read from the local File, kept in IndexedDB). MBTiles is SQLite and
// is not read in the browser: the operator is told to convert it to PMTiles.
import type { FeatureCollection } from 'geojson';
import { Emitter } from '../lib/emitter';
import { chartFileKind } from '../lib/tiles';
import { h, pickLocalFile, reportError, toast } from '../ui';
import { chartStore } from './chartstore';
import L from './leaflet';
import { PmtilesLayer, openRasterArchive } from './pmtiles';

interface Overlay {
  id: string;
  name: string;
  kind: 'geojson' | 'pmtiles';
  layer: L.Layer;
  visible: boolean;
  /** GeoJSON layers: the data, to keep in localStorage */
  data?: unknown;
  bounds: L.LatLngBounds | null;
  /** raster layers: what the archive says about itself */
  info?: string;
}

const KEY = 'pierside.charts';
const STYLE: L.PathOptions = { color: '#8e24aa', weight: 2.5, opacity: 0.9, fillColor: '#8e24aa', fillOpacity: 0.08 };
export const CHART_ACCEPT = '.geojson,.json,.pmtiles,application/geo+json,application/json';
export const MBTILES_NOTE = 'MBTiles is an SQLite file that this offline console does not read: convert it first (pmtiles convert chart.mbtiles chart.pmtiles) and add the .pmtiles file.';

export class ChartOverlays {
  readonly events = new Emitter<{ change: null }>();
  private list: Overlay[] = [];
  private seq = 0;

  constructor(private readonly map: L.Map) {
    try {
      const saved = JSON.parse(localStorage.getItem(KEY) ?? '[]') as { name: string; data: unknown; visible?: boolean }[];
      for (const s of saved) this.add(s.name, s.data, s.visible !== false, false);
    } catch {
      /* nothing stored */
    }
    void this.restoreRasters();
  }

  get overlays(): readonly Overlay[] {
    return this.list;
  }

  private newId(): string {
    return `chart-${Date.now().toString(36)}-${++this.seq}`;
  }

  private persist(): void {
    try {
      const vec = this.list.filter((o) => o.kind === 'geojson');
      const text = JSON.stringify(vec.map((o) => ({ name: o.name, data: o.data, visible: o.visible })));
      if (text.length < 4_000_000) localStorage.setItem(KEY, text);
    } catch {
      toast('The chart layer is too large to keep across reloads; it stays until the page is closed.', 'warn');
    }
  }

  private async restoreRasters(): Promise<void> {
    let stored;
    try {
      stored = await chartStore.all();
    } catch {
      return;
    }
    for (const c of stored) {
      try {
        const file = c.file instanceof File ? c.file : new File([c.file], c.name);
        await this.addRaster(file, { id: c.id, visible: c.visible, persist: false, fit: false });
      } catch (e) {
        reportError(e, `Reopening the chart ${c.name}`);
      }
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
    const b = layer.getBounds();
    const o: Overlay = { id: this.newId(), name, kind: 'geojson', layer, visible, data, bounds: b.isValid() ? b : null };
    if (visible) layer.addTo(this.map);
    this.list.push(o);
    if (persist) this.persist();
    this.events.emit('change', null);
    return true;
  }

  /** Adds a raster PMTiles archive from a local file. Throws (in words) when it cannot be shown. */
  async addRaster(file: File, opts: { id?: string; visible?: boolean; persist?: boolean; fit?: boolean } = {}): Promise<Overlay> {
    const src = await openRasterArchive(file);
    const layer = new PmtilesLayer(src);
    const hd = src.header;
    const o: Overlay = {
      id: opts.id ?? this.newId(),
      name: file.name,
      kind: 'pmtiles',
      layer,
      visible: opts.visible !== false,
      bounds: src.bounds,
      info: `${src.title ? `${src.title} · ` : ''}raster ${src.mime.replace('image/', '').toUpperCase()}, zoom ${hd.minZoom}–${hd.maxZoom}, ${hd.numAddressedTiles} tile(s)`,
    };
    if (o.visible) layer.addTo(this.map);
    this.list.push(o);
    if (opts.persist !== false) {
      try {
        await chartStore.put({ id: o.id, name: o.name, file, visible: o.visible });
      } catch {
        toast(`The chart ${file.name} stays until the page is closed (this browser did not keep it).`, 'warn');
      }
    }
    if (opts.fit !== false && o.bounds) this.map.fitBounds(o.bounds, { maxZoom: Math.max(hd.maxZoom, 12) });
    this.events.emit('change', null);
    return o;
  }

  async importFile(): Promise<void> {
    const f = await pickLocalFile(CHART_ACCEPT, 'import-chart-file');
    if (!f) return;
    await this.importLocal(f);
  }

  async importLocal(f: File): Promise<void> {
    const kind = chartFileKind(f.name);
    if (kind === 'mbtiles') return void toast(MBTILES_NOTE, 'warn', 9000);
    if (kind === 'unknown') return void toast(`${f.name}: a chart layer is a GeoJSON (.geojson, .json) or a raster PMTiles (.pmtiles) file.`, 'warn', 7000);
    if (kind === 'pmtiles') {
      try {
        const o = await this.addRaster(f);
        toast(`Raster chart ${f.name} added (${o.info}).`, 'ok', 3500);
      } catch (e) {
        toast(`Reading ${f.name}: ${(e as Error)?.message ?? String(e)}`, 'error');
      }
      return;
    }
    try {
      const data = JSON.parse(await f.text()) as unknown;
      if (this.add(f.name, data)) {
        const o = this.list[this.list.length - 1];
        if (o.bounds) this.map.fitBounds(o.bounds, { maxZoom: 16 });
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
    if (o.kind === 'geojson') this.persist();
    else void this.persistRaster(o);
    this.events.emit('change', null);
  }

  private async persistRaster(o: Overlay): Promise<void> {
    try {
      const all = await chartStore.all();
      const c = all.find((x) => x.id === o.id);
      if (c) await chartStore.put({ ...c, visible: o.visible });
    } catch {
      /* not kept: fine */
    }
  }

  zoomTo(id: string): void {
    const o = this.list.find((x) => x.id === id);
    if (o?.bounds) this.map.fitBounds(o.bounds, { maxZoom: 16 });
  }

  remove(id: string): void {
    const o = this.list.find((x) => x.id === id);
    if (!o) return;
    o.layer.remove();
    this.list = this.list.filter((x) => x !== o);
    if (o.kind === 'geojson') this.persist();
    else void chartStore.remove(o.id).catch(() => undefined);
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
      const zoom = h('button', { class: 'btn btn-small', type: 'button', title: 'Zoom to the layer', 'data-testid': `chart-zoom-${o.name}`, disabled: !o.bounds }, '⌖');
      zoom.addEventListener('click', () => charts.zoomTo(o.id));
      const rm = h('button', { class: 'btn btn-small', type: 'button', title: 'Remove layer', 'data-testid': `chart-remove-${o.name}` }, '✕');
      rm.addEventListener('click', () => charts.remove(o.id));
      box.append(
        h(
          'div',
          { class: 'layer-row', 'data-testid': `chart-row-${o.name}`, 'data-kind': o.kind, title: o.info ?? '' },
          h('label', { class: 'toggle' }, cb, o.name, o.kind === 'pmtiles' ? h('span', { class: 'muted small' }, ' (raster)') : null),
          zoom,
          rm,
        ),
      );
    }
  };
  charts.events.on('change', render);
  render();
  return box;
}
