// Every message the server can send goes through the console's handlers and none is dropped as
// unknown. The messages are the server's own: tests/fixtures/server-messages.json is captured from
// a real server running a simulated execution (scripts/capture_console_fixtures.py; the few kinds
// a simulated run does not produce, a battery running out and the real vehicles' notices, are built
// there by the server's models), and tests/test_console_fixtures.py checks each against those
// models. KINDS is keyed by the generated union's types and kinds: a new server message type fails
// the type check here until it is listed, and this test until the fixtures hold one.
import { describe, expect, it } from 'vitest';
import type { EventMessage, ExecutionMessage, ProgressMessage, VehicleMessage, VehicleNoticeKind } from '../src/api/messages';
import { type ExecState, applyMessage, newExec } from '../src/lib/execstate';
import { progressStep } from '../src/lib/progress';
import fixtures from './fixtures/server-messages.json';

// the JSON's literal types are widened by the import; the server's models validate the file
const captured = fixtures as unknown as {
  planning: ProgressMessage[];
  execution: ExecutionMessage[];
  replay: ExecutionMessage[];
  supplement: ExecutionMessage[];
};

type Key<M> = M extends { type: 'event' } ? `event:${EventMessage['kind']}` : M extends { type: infer T extends string } ? T : never;
const KINDS: Record<Key<ExecutionMessage>, true> = {
  state: true, 'event:start': true, 'event:end': true, 'event:abandoned': true, 'event:battery_empty': true,
  'event:replanned': true, 'event:replan_failed': true, 'event:preflight': true, 'event:stopped': true,
  'event:emergency_abort': true, 'event:home': true, alert: true, proposal: true, done: true, vehicle: true,
};
const NOTICES: Record<VehicleNoticeKind, true> = {
  dispatched: true, dispatch_failed: true, plan_completed: true, plan_failed: true, vehicle_error: true,
  contact_lost: true, contact_regained: true, entity_missing: true, onboard: true,
};

const keyOf = (m: ExecutionMessage): string => (m.type === 'event' ? `event:${m.kind}` : m.type);
const every = [...captured.execution, ...captured.supplement];
function first<K extends string>(key: K): ExecutionMessage {
  const m = every.find((x) => keyOf(x) === key);
  if (!m) throw new Error(`no ${key} in the fixtures`);
  return m;
}
const notice = (kind: VehicleNoticeKind): VehicleMessage =>
  every.find((m): m is VehicleMessage => m.type === 'vehicle' && m.kind === kind)!;

const planId = (captured.execution[0] as Extract<ExecutionMessage, { type: 'state' }>).plan_id;
const fresh = (): ExecState => newExec(captured.execution[0].execution_id, planId);

describe('execution stream messages (captured from a real server)', () => {
  it('the fixtures hold every message type and vehicle notice the server can send', () => {
    expect(new Set(every.map(keyOf))).toEqual(new Set(Object.keys(KINDS)));
    expect(new Set(every.filter((m) => m.type === 'vehicle').map((m) => (m as VehicleMessage).kind))).toEqual(new Set(Object.keys(NOTICES)));
  });

  it.each(every.map((m, i) => [`${i} ${keyOf(m)}${m.type === 'vehicle' ? `:${m.kind}` : ''}`, m] as [string, ExecutionMessage]))(
    '%s is handled and changes what the console shows', (_key, msg) => {
      const before = fresh();
      const r = applyMessage(before, msg, 120);
      expect(r.known).toBe(true);
      // handled means seen: a new state, or something for the operator
      expect(r.exec !== before || r.effects.length > 0).toBe(true);
      expect(before).toEqual(fresh()); // the old state is never changed in place
    });

  it('follows the whole live stream in order to the end, and a replay ends the same', () => {
    let e = fresh();
    for (const m of captured.execution) {
      const r = applyMessage(e, m, 120);
      expect(r.known).toBe(true);
      e = r.exec;
    }
    const done = captured.execution.at(-1)!;
    expect(done.type).toBe('done');
    expect(e.status).toBe((done as Extract<ExecutionMessage, { type: 'done' }>).status);
    expect(e.tasksLeft).toEqual((done as Extract<ExecutionMessage, { type: 'done' }>).tasks_left);
    const replanned = first('event:replanned') as EventMessage;
    expect(e.planId).toBe(replanned.plan_id);
    expect(e.delivered).toEqual((done as Extract<ExecutionMessage, { type: 'done' }>).delivered_tasks);
    expect(e.discrepancy.length).toBeGreaterThan(0);
    expect(captured.replay.at(-1)).toEqual(done);
  });

  it('drops a message type it does not know, and says so', () => {
    const r = applyMessage(fresh(), { type: 'plan', plan_id: 'p-2' } as unknown as ExecutionMessage, 120);
    expect(r.known).toBe(false);
    expect(r.effects).toEqual([]);
  });

  it('shows the replan-failed toast the server asks for, and keeps the plan', () => {
    const failed = first('event:replan_failed') as EventMessage;
    const r = applyMessage(fresh(), failed, 120);
    expect(r.exec.planId).toBe(planId);
    expect(r.effects).toContainEqual({ kind: 'toast', level: 'warn', ms: 7000, text: `Replan gave no new plan (${failed.status}): ${failed.message}.` });
  });

  it('switches plan on replanned, placing the new plan at at_s', () => {
    const replanned = first('event:replanned') as EventMessage;
    const r = applyMessage(fresh(), replanned, 120);
    expect(r.exec.planId).toBe(replanned.plan_id);
    expect(r.exec.planStart[replanned.plan_id!]).toBe(replanned.at_s);
    expect(r.effects).toContainEqual({ kind: 'switched', planId: replanned.plan_id });
  });

  it('reads state, delivered data, drift, the end', () => {
    const state = first('state') as Extract<ExecutionMessage, { type: 'state' }>;
    let e = applyMessage(fresh(), state, 120).exec;
    expect(e.simTime).toBe(state.sim_time_s);
    expect(Object.keys(e.vehicles).sort()).toEqual(Object.keys(state.vehicles).sort());
    const comm = every.find((m): m is EventMessage => m.type === 'event' && m.kind === 'end' && m.action === 'communicate')!;
    const end = applyMessage(e, comm, 20);
    e = end.exec;
    expect(e.delivered).toEqual([comm.task]);
    // its end against the planned end, past a 20 s threshold: a client drift alert, raised once
    expect(Math.abs(comm.actual_s - comm.planned_end_s!)).toBeGreaterThan(20);
    expect(e.alerts.map((a) => a.source)).toEqual(['client']);
    expect(applyMessage(e, comm, 20).exec.alerts).toHaveLength(1);
    const done = applyMessage(e, first('done'), 120);
    expect(done.exec.status).toBe('done');
    expect(done.exec.discrepancy.length).toBeGreaterThan(0);
    expect(done.effects).toContainEqual({ kind: 'finished', status: 'done' });
  });

  it('keeps the latest proposal once', () => {
    const proposal = first('proposal') as Extract<ExecutionMessage, { type: 'proposal' }>;
    const r = applyMessage(fresh(), proposal, 120);
    expect(r.exec.proposal?.plan_id).toBe(proposal.plan_id);
    expect(r.exec.proposal).not.toHaveProperty('type');
    expect(applyMessage(r.exec, proposal, 120).effects).toEqual([]);
  });

  it('keeps who failed and why, who is stopped or sent home, and the tasks an end leaves', () => {
    const failed = applyMessage(fresh(), notice('plan_failed'), 120).exec;
    expect(failed.failures).toEqual({ 'auv-1': notice('plan_failed').message });
    expect(failed.stopped).toEqual(['auv-1']);
    const stopped = first('event:stopped') as EventMessage;
    const home = first('event:home') as EventMessage;
    let e = applyMessage(fresh(), stopped, 120).exec;
    expect(e.stopped).toEqual([stopped.vehicle]);
    const sent = applyMessage(e, home, 120);
    expect(sent.exec.stopped).toEqual([stopped.vehicle]); // on its way home: still no work by default
    expect(sent.effects).toContainEqual({ kind: 'toast', level: 'ok', ms: 7000, text: home.message });
    e = applyMessage(e, { ...(first('done') as Extract<ExecutionMessage, { type: 'done' }>), status: 'aborted', tasks_left: ['c-9'] }, 120).exec;
    expect(e.status).toBe('aborted');
    expect(e.tasksLeft).toEqual(['c-9']);
  });

  it('turns a vehicle link failure into an alert, a dispatch answer into a notice', () => {
    const bad = applyMessage(fresh(), notice('dispatch_failed'), 120);
    expect(bad.exec.alerts[0]).toMatchObject({ source: 'vehicle', vehicle: 'auv-1' });
    expect(bad.effects).toContainEqual(expect.objectContaining({ kind: 'toast', level: 'error' }));
    const ok = applyMessage(fresh(), notice('dispatched'), 120);
    expect(ok.exec.alerts).toHaveLength(0);
    expect(ok.exec.notices).toHaveLength(1);
  });
});

describe('planning progress messages (captured from a real server)', () => {
  const pick = <K extends ProgressMessage['type']>(type: K) => captured.planning.find((m): m is Extract<ProgressMessage, { type: K }> => m.type === type)!;
  const samples: { [K in ProgressMessage['type']]: Extract<ProgressMessage, { type: K }> } = {
    started: pick('started'), progress: pick('progress'), done: pick('done'),
  };
  const pid = samples.started.plan_id;

  it.each(Object.entries(samples))('%s is handled', (_k, msg) => {
    const r = progressStep(msg, pid);
    expect(r.known).toBe(true);
    expect(r.point !== null || r.over || r.solving === pid).toBe(true);
  });

  it('follows its own solve only', () => {
    expect(progressStep(samples.started, null).solving).toBe(pid);
    expect(progressStep(samples.progress, pid).point).toEqual({ engine: samples.progress.engine, t_s: samples.progress.t_s, makespan_s: samples.progress.makespan_s });
    expect(progressStep({ ...samples.progress, plan_id: 'p-other' }, pid).point).toBeNull();
    expect(progressStep(samples.done, pid).over).toBe(true);
    expect(progressStep({ type: 'error' } as unknown as ProgressMessage, pid).known).toBe(false);
  });
});
