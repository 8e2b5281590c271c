// Whether the server answers: the badge in the header and `store.serverStatus`. GET /api/health
// every 2 s, and at once when the execution's WebSocket closes. A server that died refuses the
// connection: said at once (within the 2 s of the next question, or as its stream closes). One that
// hangs is said when a question has had no answer for 3 s (not sooner: a server on a loaded pier
// laptop may take a second or two, and a badge that flickers is not believed). The controls that
// need the server (dispatch, stop, replan, bring home) follow `store.serverDown`.
import { ApiError, api } from './api/client';
import { type ServerStatus, store } from './state';

const EVERY_MS = 2000;
const DEADLINE_MS = 3000;

let badge: HTMLElement | null = null;
let inFlight: Promise<void> | null = null;

const WORDS: Record<ServerStatus, string> = {
  unknown: 'server…',
  ok: 'server ok',
  unhealthy: 'server cannot plan',
  down: 'server unreachable',
};

function show(status: ServerStatus): void {
  store.setServerStatus(status);
  if (!badge) return;
  badge.textContent = WORDS[status];
  badge.className = `server-status ${status === 'ok' ? 'ok' : 'bad'}`;
  badge.dataset.status = status;
  badge.title = status === 'down' ? 'The server does not answer: dispatch, stop and replan cannot work until it is back' : '';
}

/** Asks the server now (one question at a time). */
export function checkServer(): Promise<void> {
  if (inFlight) return inFlight;
  inFlight = (async () => {
    const ctl = new AbortController();
    const timer = window.setTimeout(() => ctl.abort(), DEADLINE_MS);
    try {
      await api.health(ctl.signal);
      show('ok');
    } catch (e) {
      // an answer (HTTP 503: no engine) is a server that is up; no answer, or none in time, is down
      show(e instanceof ApiError && e.status > 0 ? 'unhealthy' : 'down');
    } finally {
      window.clearTimeout(timer);
      inFlight = null;
    }
  })();
  return inFlight;
}

export function watchServer(el: HTMLElement): void {
  badge = el;
  void checkServer();
  window.setInterval(() => void checkServer(), EVERY_MS);
}
