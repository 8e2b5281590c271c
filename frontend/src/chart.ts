// The mission's chart from the server (POST /api/tools/chart): the depth layer's bands and the
// warnings before planning (a depot, a position or a contact in a keep-out area or too shallow
// water, a survey area mostly out of reach). Asked again only when what it depends on changes;
// the server keeps its answers too, so a reload or an undo costs it a look-up.
import { ApiError, api } from './api/client';
import type { Mission } from './api/models';
import { chartKey } from './lib/chart';
import { store } from './state';

const DEBOUNCE_MS = 300;

class ChartService {
  private key = '';
  private timer: number | null = null;
  private abort: AbortController | null = null;
  /** why the last answer could not be had (null: it was) */
  error: string | null = null;

  constructor() {
    store.events.on('mission', () => this.refresh());
  }

  refresh(): void {
    const m = store.mission;
    const key = chartKey(m);
    if (key === this.key) return;
    this.key = key;
    if (this.timer !== null) window.clearTimeout(this.timer);
    this.abort?.abort();
    if (!(m.keep_out?.length || m.depth?.soundings?.length)) {
      // nothing charted: no depth layer, nothing to warn about
      this.timer = null;
      this.error = null;
      if (store.chart) store.setChart(null);
      return;
    }
    this.timer = window.setTimeout(() => {
      this.timer = null;
      void this.fetch(JSON.parse(JSON.stringify(m)) as Mission, key);
    }, DEBOUNCE_MS);
  }

  private async fetch(m: Mission, key: string): Promise<void> {
    const ctrl = new AbortController();
    this.abort = ctrl;
    try {
      const answer = await api.chart({ mission: m }, ctrl.signal);
      if (key !== this.key) return;
      this.error = null;
      store.setChart(answer);
    } catch (e) {
      if (e instanceof DOMException && e.name === 'AbortError') return;
      if (key !== this.key) return;
      // an invalid mission (being edited) has no chart yet: saving it names the field
      this.error = e instanceof ApiError ? e.detail : String(e);
      store.setChart(null);
    } finally {
      if (this.abort === ctrl) this.abort = null;
    }
  }
}

export const chart = new ChartService();
