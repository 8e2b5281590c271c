// Every message the server can send goes through the console's handlers and none is dropped as
// unknown. The samples are keyed by message type (and event kind, vehicle notice kind): a type
// added to the union in api/messages.ts without a sample here fails the type check.
import { describe, expect, it } from 'vitest';
import type { ExecutionMessage, ProgressMessage, VehicleMessage, VehicleNoticeKind } from '../src/api/messages';
import { type ExecState, applyMessage, newExec } from '../src/lib/execstate';
import { progressStep } from '../src/lib/progress';

type Key<M> = M extends { type: 'event'; kind: infer K extends string } ? `event:${K}` : M extends { type: infer T extends string } ? T : never;

const step = { vehicle: 'auv-1', action: 'survey', task: 'area-1', step: 3, plan_id: 'p-1', planned_start_s: 100, planned_end_s: 400, sim_time_s: 130 };

const notice = (kind: VehicleNoticeKind): VehicleMessage => ({ type: 'vehicle', kind, vehicle: 'auv-1', system: 'lauv-noptilus-1', message: `${kind} said the vehicle`, t_s: 1_700_000_000 });

const samples: { [K in Key<ExecutionMessage>]: ExecutionMessage & (K extends `event:${infer E}` ? { type: 'event'; kind: E } : { type: K }) } = {
  state: { type: 'state', execution_id: 'x-1', status: 'running', sim_time_s: 130, vehicles: { 'auv-1': { position: [-8.7, 41.18], depth_m: 2, battery_wh: 900, action: 'survey', task: 'area-1', heading_deg: 90 } }, plan_id: 'p-1', predicted_delay_s: 0, replanning: false },
  'event:start': { type: 'event', kind: 'start', ...step, actual_s: 130, execution_id: 'x-1', seq: 1 },
  'event:end': { type: 'event', kind: 'end', ...step, action: 'communicate', task: 'area-1', actual_s: 700, actual_start_s: 130, delta_s: 270, execution_id: 'x-1', seq: 2 },
  'event:abandoned': { type: 'event', kind: 'abandoned', ...step, actual_s: 200, actual_start_s: 130, execution_id: 'x-1', seq: 3 },
  'event:battery_empty': { type: 'event', kind: 'battery_empty', vehicle: 'auv-1', plan_id: 'p-1', actual_s: 900, sim_time_s: 900, seq: 4 },
  'event:replanned': { type: 'event', kind: 'replanned', at_s: 500, plan_id: 'p-2', mission_id: 'm-2', status: 'solved', engine: 'lpg', makespan_s: 1200, tasks: 3, switched: true, sim_time_s: 500, actual_s: 500, message: 'switched to plan p-2', seq: 5 },
  'event:replan_failed': { type: 'event', kind: 'replan_failed', at_s: 500, plan_id: 'p-3', mission_id: 'm-3', status: 'unsolvable', engine: 'lpg', makespan_s: null, tasks: 4, switched: false, sim_time_s: 500, actual_s: 500, message: 'no new plan (unsolvable); the old one goes on', seq: 6 },
  alert: { type: 'alert', vehicle: 'auv-1', predicted_delay_s: 300, threshold_s: 120, predicted_end_s: 1500, planned_end_s: 1200, predicted_makespan_s: 1500, planned_makespan_s: 1200, sim_time_s: 600, plan_id: 'p-1', message: 'auv-1 is predicted 300 s late (threshold 120 s)', seq: 7 },
  proposal: { type: 'proposal', at_s: 600, plan_id: 'p-9', mission_id: 'm-9', makespan_s: 700, predicted_end_s: 1300, current_predicted_end_s: 1500, gain_s: 200, message: 'a replan from 600 s would end at 1300 s', seq: 8 },
  done: { type: 'done', status: 'done', sim_time_s: 1500, makespan_s: 1500, planned_makespan_s: 1200, discrepancy: [{ vehicle: 'auv-1', action: 'survey', count: 1, mean_s: 30, std_s: 0 }], delivered_tasks: ['area-1'], message: null, seq: 9 },
  vehicle: notice('dispatched'),
};

const notices: Record<VehicleNoticeKind, VehicleMessage> = {
  dispatched: notice('dispatched'),
  dispatch_failed: notice('dispatch_failed'),
  plan_completed: notice('plan_completed'),
  plan_failed: notice('plan_failed'),
  vehicle_error: notice('vehicle_error'),
  contact_lost: notice('contact_lost'),
  contact_regained: notice('contact_regained'),
  entity_missing: notice('entity_missing'),
};

const fresh = (): ExecState => newExec('x-1', 'p-1');

describe('execution stream messages', () => {
  const all: [string, ExecutionMessage][] = [...Object.entries(samples), ...Object.entries(notices).map(([k, m]) => [`vehicle:${k}`, m] as [string, ExecutionMessage])];

  it.each(all)('%s is handled and changes what the console shows', (_key, msg) => {
    const before = fresh();
    const r = applyMessage(before, msg, 120);
    expect(r.known).toBe(true);
    // handled means seen: a new state, or something for the operator
    expect(r.exec !== before || r.effects.length > 0).toBe(true);
    expect(before).toEqual(fresh()); // the old state is never changed in place
  });

  it('drops a message type it does not know, and says so', () => {
    const r = applyMessage(fresh(), { type: 'plan', plan_id: 'p-2' } as unknown as ExecutionMessage, 120);
    expect(r.known).toBe(false);
    expect(r.effects).toEqual([]);
  });

  it('shows the replan-failed toast the server asks for, and keeps the plan', () => {
    const r = applyMessage(fresh(), samples['event:replan_failed'], 120);
    expect(r.exec.planId).toBe('p-1');
    expect(r.effects).toContainEqual({ kind: 'toast', level: 'warn', ms: 7000, text: 'Replan gave no new plan (unsolvable): no new plan (unsolvable); the old one goes on.' });
  });

  it('switches plan on replanned, placing the new plan at at_s', () => {
    const r = applyMessage(fresh(), samples['event:replanned'], 120);
    expect(r.exec.planId).toBe('p-2');
    expect(r.exec.planStart['p-2']).toBe(500);
    expect(r.effects).toContainEqual({ kind: 'switched', planId: 'p-2' });
  });

  it('reads state, delivered data, drift, the end', () => {
    let e = applyMessage(fresh(), samples.state, 120).exec;
    expect(e.simTime).toBe(130);
    expect(e.vehicles['auv-1'].action).toBe('survey');
    const end = applyMessage(e, samples['event:end'], 120);
    e = end.exec;
    expect(e.delivered).toEqual(['area-1']);
    // 700 s against a planned 400 s end: a client drift alert, raised once
    expect(e.alerts.map((a) => a.source)).toEqual(['client']);
    expect(applyMessage(e, samples['event:end'], 120).exec.alerts).toHaveLength(1);
    const done = applyMessage(e, samples.done, 120);
    expect(done.exec.status).toBe('done');
    expect(done.exec.discrepancy).toHaveLength(1);
    expect(done.effects).toContainEqual({ kind: 'finished', status: 'done' });
  });

  it('keeps the latest proposal once', () => {
    const r = applyMessage(fresh(), samples.proposal, 120);
    expect(r.exec.proposal?.plan_id).toBe('p-9');
    expect(r.exec.proposal).not.toHaveProperty('type');
    expect(applyMessage(r.exec, samples.proposal, 120).effects).toEqual([]);
  });

  it('turns a vehicle link failure into an alert, a dispatch answer into a notice', () => {
    const bad = applyMessage(fresh(), notices.dispatch_failed, 120);
    expect(bad.exec.alerts[0]).toMatchObject({ source: 'vehicle', vehicle: 'auv-1' });
    expect(bad.effects).toContainEqual(expect.objectContaining({ kind: 'toast', level: 'error' }));
    const ok = applyMessage(fresh(), notices.dispatched, 120);
    expect(ok.exec.alerts).toHaveLength(0);
    expect(ok.exec.notices).toHaveLength(1);
  });
});

describe('planning progress messages', () => {
  const samples: { [K in ProgressMessage['type']]: Extract<ProgressMessage, { type: K }> } = {
    started: { type: 'started', plan_id: 'p-1', engine: 'lpg', time_limit_s: 10 },
    progress: { type: 'progress', plan_id: 'p-1', engine: 'lpg', t_s: 1.5, makespan_s: 900 },
    done: { type: 'done', plan_id: 'p-1', status: 'solved', makespan_s: 900 },
  };

  it.each(Object.entries(samples))('%s is handled', (_k, msg) => {
    const r = progressStep(msg, 'p-1');
    expect(r.known).toBe(true);
    expect(r.point !== null || r.over || r.solving === 'p-1').toBe(true);
  });

  it('follows its own solve only', () => {
    expect(progressStep(samples.started, null).solving).toBe('p-1');
    expect(progressStep(samples.progress, 'p-1').point).toEqual({ engine: 'lpg', t_s: 1.5, makespan_s: 900 });
    expect(progressStep({ ...samples.progress, plan_id: 'p-other' }, 'p-1').point).toBeNull();
    expect(progressStep(samples.done, 'p-1').over).toBe(true);
    expect(progressStep({ type: 'error' } as unknown as ProgressMessage, 'p-1').known).toBe(false);
  });
});
