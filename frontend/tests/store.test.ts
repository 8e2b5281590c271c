// The store owns the watched execution: a message is applied once, for the execution it is
// about, and announced; the state it replaces is never changed in place.
import { describe, expect, it } from 'vitest';
import type { ExecutionMessage } from '../src/api/messages';
import { newExec } from '../src/lib/execstate';
import { store } from '../src/state';

// a communicate's end, as the server sends it (every field present)
const end: ExecutionMessage = {
  execution_id: 'x-1', seq: 7, type: 'event', kind: 'end', vehicle: 'auv-1', action: 'communicate', task: 'c-1', step: 2,
  plan_id: 'p-1', planned_start_s: 10, planned_end_s: 20, actual_s: 400, sim_time_s: 400, actual_start_s: 12,
  actual_duration_s: 388, planned_duration_s: 10, delta_s: 378, late_s: 380, at_s: null, mission_id: null, status: null,
  engine: null, makespan_s: null, tasks: null, switched: null, message: null,
};

describe('the store and the execution', () => {
  it('applies a message to the execution it is about, and announces it', () => {
    const seen: string[] = [];
    const offs = [
      store.events.on('exec', () => seen.push('exec')),
      store.events.on('execEvent', ({ event }) => seen.push(`event:${event.kind}`)),
      store.events.on('alert', (a) => seen.push(`alert:${a.source}`)),
    ];
    const first = newExec('x-1', 'p-1');
    store.setExec(first);
    seen.length = 0;
    expect(store.applyExecMessage('x-other', end, 120)).toBeNull();
    expect(seen).toEqual([]);
    const r = store.applyExecMessage('x-1', end, 120);
    expect(r?.known).toBe(true);
    expect(seen).toEqual(['event:end', 'alert:client', 'exec']);
    expect(store.exec?.delivered).toEqual(['c-1']);
    expect(first.delivered).toEqual([]); // replaced, not changed
    store.updateExec('x-1', (e) => ({ ...e, connected: true }));
    expect(store.exec?.connected).toBe(true);
    expect(store.updateExec('x-other', (e) => ({ ...e, connected: false }))).toBeNull();
    offs.forEach((off) => off());
    store.setExec(null);
  });

  it('binds plan vehicles to systems', () => {
    store.bind('auv-1', 'lauv-noptilus-1');
    const before = store.bindings;
    store.bind('auv-2', 'lauv-noptilus-2');
    store.bind('auv-1', null);
    expect(store.bindings).toEqual({ 'auv-2': 'lauv-noptilus-2' });
    expect(before).toEqual({ 'auv-1': 'lauv-noptilus-1' });
  });
});
