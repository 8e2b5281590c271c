// Number and time formatting for the operator (metres, seconds, watt-hours).

/** Whole seconds split into sign, hours, minutes and seconds. */
function splitHms(s: number): { neg: boolean; h: number; m: number; sec: number } {
  const t = Math.round(Math.abs(s));
  const h = Math.floor(t / 3600);
  const m = Math.floor((t - h * 3600) / 60);
  return { neg: s < 0, h, m, sec: t - h * 3600 - m * 60 };
}

export function fmtDuration(s: number | null | undefined): string {
  if (s === null || s === undefined || !Number.isFinite(s)) return '—';
  const { neg, h, m, sec } = splitHms(s);
  const body = h > 0 ? `${h}h ${String(m).padStart(2, '0')}m ${String(sec).padStart(2, '0')}s` : m > 0 ? `${m}m ${String(sec).padStart(2, '0')}s` : `${sec}s`;
  return neg ? `-${body}` : body;
}

/** Clock-style elapsed time: 1:02:03 or 2:03. */
export function fmtClock(s: number): string {
  const { neg, h, m, sec } = splitHms(s);
  const body = h > 0 ? `${h}:${String(m).padStart(2, '0')}:${String(sec).padStart(2, '0')}` : `${m}:${String(sec).padStart(2, '0')}`;
  return neg ? `-${body}` : body;
}

/** Always hours, minutes and seconds, two digits each: 01:02:03 (hours grow past 99 as needed). */
export function fmtHms(s: number | null | undefined): string {
  if (s === null || s === undefined || !Number.isFinite(s)) return '—';
  const { neg, h, m, sec } = splitHms(s);
  const body = `${String(h).padStart(2, '0')}:${String(m).padStart(2, '0')}:${String(sec).padStart(2, '0')}`;
  return neg ? `-${body}` : body;
}

export function fmtDistance(m: number | null | undefined): string {
  if (m === null || m === undefined || !Number.isFinite(m)) return '—';
  return m >= 1000 ? `${(m / 1000).toFixed(2)} km` : `${Math.round(m)} m`;
}

export function fmtArea(m2: number | null | undefined): string {
  if (m2 === null || m2 === undefined || !Number.isFinite(m2)) return '—';
  if (m2 >= 1e6) return `${(m2 / 1e6).toFixed(2)} km²`;
  if (m2 >= 1e4) return `${(m2 / 1e4).toFixed(2)} ha`;
  return `${Math.round(m2)} m²`;
}

export function fmtEnergy(wh: number | null | undefined): string {
  if (wh === null || wh === undefined || !Number.isFinite(wh)) return '—';
  return wh >= 100 ? `${Math.round(wh)} Wh` : `${wh.toFixed(1)} Wh`;
}

export function fmtNum(x: number | null | undefined, digits = 1): string {
  if (x === null || x === undefined || !Number.isFinite(x)) return '—';
  return x.toFixed(digits);
}

/** 41.18500 -> 41°11.100'N */
export function fmtLatLon(lat: number, lon: number): string {
  const dm = (v: number, pos: string, neg: string, degW: number) => {
    const a = Math.abs(v);
    const d = Math.floor(a);
    const m = (a - d) * 60;
    return `${String(d).padStart(degW, '0')}°${m.toFixed(3).padStart(6, '0')}'${v >= 0 ? pos : neg}`;
  };
  return `${dm(lat, 'N', 'S', 2)} ${dm(lon, 'E', 'W', 3)}`;
}

export function escapeHtml(s: string): string {
  return s.replace(/[&<>"']/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;', "'": '&#39;' })[c] as string);
}
