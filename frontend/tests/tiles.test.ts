import { PMTiles } from 'pmtiles';
import { describe, expect, it } from 'vitest';
import { archiveTile, chartFileKind, headerBounds, lonLatToTile, tileMime, tileToLonLat, zoomRange } from '../src/lib/tiles';
import { buildPmtiles, memorySource } from './pmtiles-fixture';

const PNG = new Uint8Array([0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a, 1, 2, 3, 4]);

describe('chart files', () => {
  it('takes GeoJSON and PMTiles, recognises MBTiles only to refuse it', () => {
    expect(chartFileKind('harbour.geojson')).toBe('geojson');
    expect(chartFileKind('Soundings.JSON')).toBe('geojson');
    expect(chartFileKind('chart 2133.pmtiles')).toBe('pmtiles');
    expect(chartFileKind('chart.mbtiles')).toBe('mbtiles');
    expect(chartFileKind('chart.tif')).toBe('unknown');
  });
  it('maps tile types to image types, and vector tiles to none', () => {
    expect(tileMime(2)).toBe('image/png');
    expect(tileMime(3)).toBe('image/jpeg');
    expect(tileMime(4)).toBe('image/webp');
    expect(tileMime(5)).toBe('image/avif');
    expect(tileMime(1)).toBeNull();
    expect(tileMime(0)).toBeNull();
  });
});

describe('tile coordinates', () => {
  it('maps Leaflet tiles to the archive, wrapping x and refusing what it cannot hold', () => {
    const h = { minZoom: 10, maxZoom: 14 };
    expect(archiveTile({ z: 12, x: 1948, y: 1532 }, h)).toEqual({ z: 12, x: 1948, y: 1532 });
    expect(archiveTile({ z: 12, x: 1948 + 4096, y: 1532 }, h)).toEqual({ z: 12, x: 1948, y: 1532 });
    expect(archiveTile({ z: 12, x: -1, y: 0 }, h)).toEqual({ z: 12, x: 4095, y: 0 });
    expect(archiveTile({ z: 12, x: 0, y: 4096 }, h)).toBeNull();
    expect(archiveTile({ z: 12, x: 0, y: -1 }, h)).toBeNull();
    expect(archiveTile({ z: 9, x: 0, y: 0 }, h)).toBeNull();
    expect(archiveTile({ z: 15, x: 0, y: 0 }, h)).toBeNull();
  });
  it('finds the slippy tile of Leixões and back', () => {
    const t = lonLatToTile(-8.7005, 41.1845, 12);
    expect(t).toEqual({ z: 12, x: 1949, y: 1532 });
    const [w, n] = tileToLonLat(t.x, t.y, 12);
    const [e, s] = tileToLonLat(t.x + 1, t.y + 1, 12);
    expect(w).toBeLessThanOrEqual(-8.7005);
    expect(e).toBeGreaterThan(-8.7005);
    expect(n).toBeGreaterThan(41.1845);
    expect(s).toBeLessThanOrEqual(41.1845);
  });
  it('reads the bounds and the zoom range of a header', () => {
    expect(headerBounds({ minLon: -8.72, minLat: 41.17, maxLon: -8.68, maxLat: 41.2 })).toEqual([
      [41.17, -8.72],
      [41.2, -8.68],
    ]);
    expect(headerBounds({ minLon: 0, minLat: 0, maxLon: 0, maxLat: 0 })).toBeNull();
    expect(headerBounds({ minLon: -200, minLat: 0, maxLon: 1, maxLat: 1 })).toBeNull();
    expect(zoomRange({ minZoom: 12, maxZoom: 12 })).toEqual({ minNativeZoom: 12, maxNativeZoom: 12, minZoom: 10, maxZoom: 18 });
    expect(zoomRange({ minZoom: 0, maxZoom: 16 }, 3, 20)).toEqual({ minNativeZoom: 0, maxNativeZoom: 16, minZoom: 3, maxZoom: 20 });
  });
});

describe('a PMTiles v3 archive written by hand', () => {
  it('is read back by the pmtiles package, tile by tile', async () => {
    const t = lonLatToTile(-8.7005, 41.1845, 12);
    const other = new Uint8Array([...PNG, 9, 9]);
    const buf = buildPmtiles({
      tiles: [
        { ...t, data: PNG },
        { z: 12, x: t.x + 1, y: t.y, data: other },
      ],
      bounds: [-8.75, 41.15, -8.6, 41.25],
      metadata: { name: 'test chart', attribution: 'made in a test' },
    });
    const archive = new PMTiles(memorySource(buf));
    const h = await archive.getHeader();
    expect(h.specVersion).toBe(3);
    expect(h.tileType).toBe(2);
    expect([h.minZoom, h.maxZoom]).toEqual([12, 12]);
    expect(headerBounds(h)).toEqual([
      [41.15, -8.75],
      [41.25, -8.6],
    ]);
    const a = archiveTile({ z: 12, x: t.x, y: t.y }, h)!;
    const r = await archive.getZxy(a.z, a.x, a.y);
    expect(new Uint8Array(r!.data)).toEqual(PNG);
    const r2 = await archive.getZxy(12, t.x + 1, t.y);
    expect(new Uint8Array(r2!.data)).toEqual(other);
    expect(await archive.getZxy(12, t.x, t.y + 1)).toBeUndefined();
    expect(await archive.getMetadata()).toEqual({ name: 'test chart', attribution: 'made in a test' });
  });
  it('repeats one tile over a run of Hilbert ids', async () => {
    const t = lonLatToTile(-8.7005, 41.1845, 12);
    const buf = buildPmtiles({ tiles: [{ ...t, data: PNG, runLength: 3 }] });
    const archive = new PMTiles(memorySource(buf));
    const { tileIdToZxy, zxyToTileId } = await import('pmtiles');
    const id = zxyToTileId(12, t.x, t.y);
    for (const k of [0, 1, 2]) {
      const [z, x, y] = tileIdToZxy(id + k);
      expect(new Uint8Array((await archive.getZxy(z, x, y))!.data)).toEqual(PNG);
    }
    const [z, x, y] = tileIdToZxy(id + 3);
    expect(await archive.getZxy(z, x, y)).toBeUndefined();
  });
});
