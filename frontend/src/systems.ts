// The real vehicles heard on the server's IMC link: GET /api/systems every 1.5 s into the store.
import { ApiError, api } from './api/client';
import { store } from './state';

const POLL_MS = 1500;
let timer: number | null = null;

async function poll(): Promise<void> {
  try {
    store.setSystems(await api.systems(), null);
  } catch (e) {
    // a server without the IMC link answers 404: say so, do not toast every 1.5 s
    const why = e instanceof ApiError ? (e.status === 404 ? 'this server offers no real vehicles (GET /api/systems: 404)' : e.detail) : String(e);
    store.setSystems([], why);
  }
}

export function startSystemsPolling(): void {
  if (timer !== null) return;
  void poll();
  timer = window.setInterval(() => void poll(), POLL_MS);
}

/** How long ago a system was last heard, in words ("3 s ago"). */
export function heardAgo(lastHeardS: number): string {
  if (!Number.isFinite(lastHeardS)) return '—';
  const s = Math.max(0, lastHeardS);
  return s < 90 ? `${s.toFixed(s < 10 ? 1 : 0)} s ago` : `${Math.round(s / 60)} min ago`;
}
