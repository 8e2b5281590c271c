// A minimal PMTiles v3 writer for the tests (the pmtiles package only reads): a 127-byte header,
// an uncompressed root directory, JSON metadata, then the tile data. The same layout as the
// Python writer of the end-to-end test (tests/e2e/test_console_more.py).
import { type Source, zxyToTileId } from 'pmtiles';

function varint(out: number[], v: number): void {
  let n = v;
  while (n >= 0x80) {
    out.push((n & 0x7f) | 0x80);
    n = Math.floor(n / 128);
  }
  out.push(n);
}

export interface FixtureTile {
  z: number;
  x: number;
  y: number;
  data: Uint8Array;
  runLength?: number;
}

export function buildPmtiles(opts: { tiles: FixtureTile[]; tileType?: number; bounds?: [number, number, number, number]; metadata?: unknown }): Uint8Array {
  const tiles = [...opts.tiles].map((t) => ({ ...t, id: zxyToTileId(t.z, t.x, t.y) })).sort((a, b) => a.id - b.id);
  const dir: number[] = [];
  varint(dir, tiles.length);
  let last = 0;
  for (const t of tiles) {
    varint(dir, t.id - last);
    last = t.id;
  }
  for (const t of tiles) varint(dir, t.runLength ?? 1);
  for (const t of tiles) varint(dir, t.data.length);
  let off = 0;
  for (const t of tiles) {
    varint(dir, off + 1); // offset + 1 (0 would mean "right after the previous one")
    off += t.data.length;
  }
  const meta = new TextEncoder().encode(JSON.stringify(opts.metadata ?? {}));
  const tileData = new Uint8Array(off);
  off = 0;
  for (const t of tiles) {
    tileData.set(t.data, off);
    off += t.data.length;
  }
  const rootOff = 127;
  const metaOff = rootOff + dir.length;
  const dataOff = metaOff + meta.length;
  const buf = new Uint8Array(dataOff + tileData.length);
  const v = new DataView(buf.buffer);
  buf.set(new TextEncoder().encode('PMTiles'), 0);
  v.setUint8(7, 3);
  const u64 = (at: number, n: number) => {
    v.setUint32(at, n % 2 ** 32, true);
    v.setUint32(at + 4, Math.floor(n / 2 ** 32), true);
  };
  u64(8, rootOff);
  u64(16, dir.length);
  u64(24, metaOff);
  u64(32, meta.length);
  u64(40, 0);
  u64(48, 0);
  u64(56, dataOff);
  u64(64, tileData.length);
  u64(72, tiles.reduce((s, t) => s + (t.runLength ?? 1), 0));
  u64(80, tiles.length);
  u64(88, tiles.length);
  v.setUint8(96, 1); // clustered
  v.setUint8(97, 1); // internal compression: none
  v.setUint8(98, 1); // tile compression: none
  v.setUint8(99, opts.tileType ?? 2);
  const zs = tiles.map((t) => t.z);
  v.setUint8(100, Math.min(...zs));
  v.setUint8(101, Math.max(...zs));
  const [w, s, e, n] = opts.bounds ?? [-180, -85, 180, 85];
  v.setInt32(102, Math.round(w * 1e7), true);
  v.setInt32(106, Math.round(s * 1e7), true);
  v.setInt32(110, Math.round(e * 1e7), true);
  v.setInt32(114, Math.round(n * 1e7), true);
  v.setUint8(118, Math.max(...zs));
  v.setInt32(119, Math.round(((w + e) / 2) * 1e7), true);
  v.setInt32(123, Math.round(((s + n) / 2) * 1e7), true);
  buf.set(dir, rootOff);
  buf.set(meta, metaOff);
  buf.set(tileData, dataOff);
  return buf;
}

/** An in-memory pmtiles Source (the browser reads a File through FileSource the same way). */
export function memorySource(buf: Uint8Array, key = 'memory.pmtiles'): Source {
  return {
    getKey: () => key,
    getBytes: async (offset: number, length: number) => ({ data: buf.slice(offset, offset + length).buffer as ArrayBuffer }),
  };
}
