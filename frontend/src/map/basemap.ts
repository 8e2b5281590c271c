// Offline basemap: Natural Earth land (world-atlas topojson, 50 m and 10 m) and the
// hand-drawn Leixões harbour outline, drawn as vector layers on a sea-coloured background.
import type { Feature, FeatureCollection, Geometry, MultiPolygon, Polygon } from 'geojson';
import { feature } from 'topojson-client';
import type { GeometryCollection, Topology } from 'topojson-specification';
import land10Url from 'world-atlas/land-10m.json?url';
import land50Url from 'world-atlas/land-50m.json?url';
import leixoesText from '../data/leixoes.geojson?raw';
import L from './leaflet';

const LAND_STYLE: L.PathOptions = { color: '#2b2b2b', weight: 1.6, fillColor: '#efe4c6', fillOpacity: 1, interactive: false };

interface LandPiece {
  bounds: L.LatLngBounds;
  geom: Polygon;
  layer?: L.GeoJSON;
}

async function loadTopology(url: string): Promise<Feature<MultiPolygon | Polygon>[]> {
  const res = await fetch(url);
  if (!res.ok) throw new Error(`land data ${url}: HTTP ${res.status}`);
  const topo = (await res.json()) as Topology<{ land: GeometryCollection }>;
  const fc = feature(topo, topo.objects.land) as unknown as FeatureCollection<MultiPolygon | Polygon> | Feature<MultiPolygon | Polygon>;
  return 'features' in fc ? fc.features : [fc];
}

function splitPolygons(features: Feature<MultiPolygon | Polygon>[]): LandPiece[] {
  const out: LandPiece[] = [];
  for (const f of features) {
    const polys = f.geometry.type === 'MultiPolygon' ? f.geometry.coordinates : [f.geometry.coordinates];
    for (const coords of polys) {
      let minX = 180, minY = 90, maxX = -180, maxY = -90;
      for (const [x, y] of coords[0]) {
        if (x < minX) minX = x;
        if (x > maxX) maxX = x;
        if (y < minY) minY = y;
        if (y > maxY) maxY = y;
      }
      out.push({ bounds: L.latLngBounds([minY, minX], [maxY, maxX]), geom: { type: 'Polygon', coordinates: coords } });
    }
  }
  return out;
}

/** Land at two levels of detail; at high zoom only the 10 m polygons near the view are drawn. */
class LandLayer {
  private coarse: L.GeoJSON | null = null;
  private fine: LandPiece[] | null = null;
  private shownFine = new Set<LandPiece>();
  private group = L.layerGroup();
  private renderer: L.Renderer;
  private loadingFine: Promise<void> | null = null;
  private loadingCoarse: Promise<void> | null = null;
  status = 'loading';

  constructor(private readonly map: L.Map, private readonly onStatus: (s: string) => void) {
    this.renderer = L.svg({ pane: 'basemap', padding: 0.3 });
    this.group.addTo(map);
    map.on('moveend zoomend', () => this.update());
    this.update();
  }

  private ensureFine(): Promise<void> {
    this.loadingFine ??= loadTopology(land10Url)
      .then((fs) => {
        this.fine = splitPolygons(fs);
        this.setStatus('ok');
        this.update();
      })
      .catch((e) => this.setStatus(`land (10 m) failed to load: ${(e as Error).message}`));
    return this.loadingFine;
  }

  private ensureCoarse(): Promise<void> {
    this.loadingCoarse ??= loadTopology(land50Url)
      .then((fs) => {
        this.coarse = L.geoJSON({ type: 'FeatureCollection', features: fs } as FeatureCollection, { style: () => LAND_STYLE, renderer: this.renderer, pane: 'basemap', interactive: false } as L.GeoJSONOptions);
        this.setStatus('ok');
        this.update();
      })
      .catch((e) => this.setStatus(`land (50 m) failed to load: ${(e as Error).message}`));
    return this.loadingCoarse;
  }

  private setStatus(s: string): void {
    this.status = s;
    this.onStatus(s);
  }

  private update(): void {
    const z = this.map.getZoom();
    if (z < 7) {
      void this.ensureCoarse();
      for (const p of this.shownFine) if (p.layer) this.group.removeLayer(p.layer);
      this.shownFine.clear();
      if (this.coarse && !this.group.hasLayer(this.coarse)) this.group.addLayer(this.coarse);
      return;
    }
    if (this.coarse && this.group.hasLayer(this.coarse)) this.group.removeLayer(this.coarse);
    void this.ensureFine();
    if (!this.fine) return;
    const view = this.map.getBounds().pad(0.6);
    const want = new Set<LandPiece>();
    for (const p of this.fine) if (view.intersects(p.bounds)) want.add(p);
    for (const p of this.shownFine) {
      if (!want.has(p) && p.layer) this.group.removeLayer(p.layer);
    }
    for (const p of want) {
      p.layer ??= L.geoJSON(p.geom as Geometry, { style: () => LAND_STYLE, renderer: this.renderer, pane: 'basemap', interactive: false } as L.GeoJSONOptions);
      if (!this.group.hasLayer(p.layer)) this.group.addLayer(p.layer);
    }
    this.shownFine = want;
  }
}

const DETAIL_STYLE: Record<string, L.PathOptions> = {
  water: { stroke: false, fillColor: '#cfe6f3', fillOpacity: 1 },
  land: { stroke: false, fillColor: '#efe4c6', fillOpacity: 1 },
  coast: { color: '#1f1f1f', weight: 2, opacity: 1, fill: false },
  breakwater: { color: '#111', weight: 1.5, fillColor: '#8a8a8a', fillOpacity: 1 },
  pier: { color: '#111', weight: 1.2, fillColor: '#6b6b6b', fillOpacity: 1 },
  building: { color: '#222', weight: 1, fillColor: '#c9b48b', fillOpacity: 1 },
  bridge: { color: '#222', weight: 4, opacity: 1 },
};

/** The hand-made Leixões outline, shown from zoom 11 on, with place labels from zoom 14. */
function addLeixoes(map: L.Map): void {
  const fc = JSON.parse(leixoesText) as FeatureCollection;
  const shapes = L.geoJSON(
    { ...fc, features: fc.features.filter((f) => f.properties?.kind !== 'label') } as FeatureCollection,
    {
      pane: 'detail',
      interactive: false,
      style: (f) => ({ ...(DETAIL_STYLE[String(f?.properties?.kind)] ?? DETAIL_STYLE.land), interactive: false }),
    } as L.GeoJSONOptions,
  );
  const labels = L.layerGroup();
  for (const f of fc.features) {
    if (f.properties?.kind !== 'label' || f.geometry.type !== 'Point') continue;
    const [lon, lat] = f.geometry.coordinates;
    const name = String(f.properties.name);
    L.marker([lat, lon], {
      pane: 'labels',
      interactive: false,
      keyboard: false,
      icon: L.divIcon({ className: 'place-label', html: `<span>${name}</span>`, iconSize: undefined }),
    }).addTo(labels);
  }
  const update = () => {
    const z = map.getZoom();
    if (z >= 11) shapes.addTo(map);
    else shapes.remove();
    if (z >= 14) labels.addTo(map);
    else labels.remove();
  };
  map.on('zoomend', update);
  update();
}

export function addBasemap(map: L.Map, onStatus: (s: string) => void = () => {}): void {
  new LandLayer(map, onStatus);
  addLeixoes(map);
}
