// Raster PMTiles chart layer (a scanned nautical chart, say), read in the browser from a local
// File: no server and no network. A Leaflet GridLayer whose tiles are the archive's images,
// shown through object URLs that are revoked when Leaflet drops the tile.
import { FileSource, PMTiles, type Header, type Source } from 'pmtiles';
import { archiveTile, headerBounds, tileMime, tileTypeName, zoomRange } from '../lib/tiles';
import L from './leaflet';

export interface RasterArchive {
  archive: PMTiles;
  header: Header;
  mime: string;
  bounds: L.LatLngBounds | null;
  attribution: string | null;
  title: string | null;
}

/** Reads the header (and the metadata's name and attribution) of a raster archive; throws in words. */
export async function openRasterArchive(source: File | Source): Promise<RasterArchive> {
  const archive = new PMTiles(source instanceof Blob ? new FileSource(source) : source);
  let header: Header;
  try {
    header = await archive.getHeader();
  } catch (e) {
    throw new Error(`not a PMTiles v3 archive (${(e as Error)?.message ?? String(e)})`);
  }
  const mime = tileMime(header.tileType);
  if (!mime) throw new Error(`its tiles are ${tileTypeName(header.tileType)}, and only raster tiles (PNG, JPEG, WebP, AVIF) can be shown`);
  let attribution: string | null = null;
  let title: string | null = null;
  if (header.jsonMetadataLength > 0) {
    try {
      const md = (await archive.getMetadata()) as Record<string, unknown> | null;
      if (md && typeof md.attribution === 'string') attribution = md.attribution;
      if (md && typeof md.name === 'string') title = md.name;
    } catch {
      /* metadata is optional */
    }
  }
  const b = headerBounds(header);
  return { archive, header, mime, bounds: b ? L.latLngBounds(b) : null, attribution, title };
}

type TileEl = HTMLImageElement & { _abort?: AbortController };

export class PmtilesLayer extends L.GridLayer {
  constructor(
    private readonly src: RasterArchive,
    opts: L.GridLayerOptions = {},
  ) {
    const z = zoomRange(src.header);
    super({
      pane: 'chartTiles',
      className: 'pmtiles-layer',
      tileSize: 256,
      noWrap: false,
      updateWhenIdle: true,
      keepBuffer: 1,
      ...z,
      ...(src.bounds ? { bounds: src.bounds.pad(0.02) } : {}),
      ...(src.attribution ? { attribution: src.attribution } : {}),
      ...opts,
    });
    this.on('tileunload', (e: L.TileEvent) => {
      const el = e.tile as TileEl;
      el._abort?.abort();
      if (el.src.startsWith('blob:')) URL.revokeObjectURL(el.src);
    });
  }

  protected override createTile(coords: L.Coords, done: L.DoneCallback): HTMLElement {
    const el = document.createElement('img') as TileEl;
    el.alt = '';
    el.setAttribute('role', 'presentation');
    el.decoding = 'async';
    const t = archiveTile(coords, this.src.header);
    if (!t) {
      el.style.visibility = 'hidden';
      window.setTimeout(() => done(undefined, el), 0);
      return el;
    }
    const ctl = new AbortController();
    el._abort = ctl;
    this.src.archive
      .getZxy(t.z, t.x, t.y, ctl.signal)
      .then((r) => {
        el._abort = undefined;
        if (!r || !r.data.byteLength) {
          // a tile the archive does not have: nothing to draw there
          el.style.visibility = 'hidden';
          done(undefined, el);
          return;
        }
        el.onload = () => done(undefined, el);
        el.onerror = () => done(new Error(`tile ${t.z}/${t.x}/${t.y} is not a readable image`), el);
        el.dataset.tile = `${t.z}/${t.x}/${t.y}`;
        el.src = URL.createObjectURL(new Blob([r.data], { type: this.src.mime }));
      })
      .catch((e: unknown) => {
        if ((e as Error)?.name === 'AbortError') return;
        done(e instanceof Error ? e : new Error(String(e)), el);
      });
    return el;
  }
}
