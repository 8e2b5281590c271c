// Pure helpers for raster chart archives (PMTiles): which files the console reads, the image type
// of a tile, the Leaflet-side view of an archive's header, and the map from a Leaflet tile to the
// archive's tile (wrapping x, refusing what the archive cannot hold).
import type { Header } from 'pmtiles';

export type ChartFileKind = 'geojson' | 'pmtiles' | 'mbtiles' | 'unknown';

/** The kind of a chart file from its name. MBTiles (SQLite) is recognised only to be refused. */
export function chartFileKind(name: string): ChartFileKind {
  const n = name.trim().toLowerCase();
  if (n.endsWith('.pmtiles')) return 'pmtiles';
  if (n.endsWith('.mbtiles')) return 'mbtiles';
  if (n.endsWith('.geojson') || n.endsWith('.json')) return 'geojson';
  return 'unknown';
}

/** PMTiles v3 tile types (the spec's numbers): 1 MVT, 2 PNG, 3 JPEG, 4 WebP, 5 AVIF, 6 MLT. */
export function tileMime(tileType: number): string | null {
  switch (tileType) {
    case 2:
      return 'image/png';
    case 3:
      return 'image/jpeg';
    case 4:
      return 'image/webp';
    case 5:
      return 'image/avif';
    default:
      return null;
  }
}

export function tileTypeName(tileType: number): string {
  return ['unknown', 'MVT vector', 'PNG', 'JPEG', 'WebP', 'AVIF', 'MLT vector'][tileType] ?? `type ${tileType}`;
}

/** [[south, west], [north, east]] from the header, or null when the archive gives no usable box. */
export function headerBounds(h: Pick<Header, 'minLon' | 'minLat' | 'maxLon' | 'maxLat'>): [[number, number], [number, number]] | null {
  const { minLon, minLat, maxLon, maxLat } = h;
  if (![minLon, minLat, maxLon, maxLat].every(Number.isFinite)) return null;
  if (!(maxLon > minLon && maxLat > minLat)) return null;
  if (minLat < -90 || maxLat > 90 || minLon < -180 || maxLon > 180) return null;
  return [
    [minLat, minLon],
    [maxLat, maxLon],
  ];
}

export interface ZoomRange {
  /** zooms the archive holds tiles for; Leaflet scales them beyond (over- and under-zoom) */
  minNativeZoom: number;
  maxNativeZoom: number;
  /** zooms the layer draws at: a few levels past the archive's on either side */
  minZoom: number;
  maxZoom: number;
}

export function zoomRange(h: Pick<Header, 'minZoom' | 'maxZoom'>, mapMin = 3, mapMax = 20): ZoomRange {
  const lo = Math.max(0, Math.min(h.minZoom, h.maxZoom));
  const hi = Math.max(lo, Math.max(h.minZoom, h.maxZoom));
  return {
    minNativeZoom: lo,
    maxNativeZoom: hi,
    minZoom: Math.max(mapMin, lo - 2),
    maxZoom: Math.max(mapMin, Math.min(mapMax, hi + 6)),
  };
}

/** The archive tile for a Leaflet tile coordinate (XYZ, y down as PMTiles), or null. */
export function archiveTile(c: { x: number; y: number; z: number }, h: Pick<Header, 'minZoom' | 'maxZoom'>): { z: number; x: number; y: number } | null {
  const { z } = c;
  if (!Number.isInteger(z) || z < 0 || z > 26) return null;
  if (z < h.minZoom || z > h.maxZoom) return null;
  const n = 2 ** z;
  if (!Number.isInteger(c.x) || !Number.isInteger(c.y) || c.y < 0 || c.y >= n) return null;
  const x = ((c.x % n) + n) % n;
  return { z, x, y: c.y };
}

/** Slippy-map tile of a point at a zoom (Web Mercator), for tests and for centring on an archive. */
export function lonLatToTile(lon: number, lat: number, z: number): { z: number; x: number; y: number } {
  const n = 2 ** z;
  const latR = (lat * Math.PI) / 180;
  const x = Math.floor(((lon + 180) / 360) * n);
  const y = Math.floor(((1 - Math.log(Math.tan(latR) + 1 / Math.cos(latR)) / Math.PI) / 2) * n);
  return { z, x: Math.min(n - 1, Math.max(0, x)), y: Math.min(n - 1, Math.max(0, y)) };
}

/** The north-west corner of a tile, [lon, lat]. */
export function tileToLonLat(x: number, y: number, z: number): [number, number] {
  const n = 2 ** z;
  const lon = (x / n) * 360 - 180;
  const lat = (Math.atan(Math.sinh(Math.PI * (1 - (2 * y) / n))) * 180) / Math.PI;
  return [lon, lat];
}
