import { describe, expect, it } from 'vitest';
import { JobQueue } from '../src/lib/jobqueue';

/** A job that runs until released, recording that it started. */
function gate(log: string[], name: string) {
  let release = () => {};
  const job = () => {
    log.push(name);
    return new Promise<void>((r) => (release = r));
  };
  return { job, release: () => release() };
}

const tick = () => new Promise<void>((r) => setTimeout(r, 0));

describe('the job queue (coverage estimates)', () => {
  it('runs at most max jobs at once, the next when one ends, the latest job per id', async () => {
    const log: string[] = [];
    const q = new JobQueue(2);
    const a = gate(log, 'a');
    const b = gate(log, 'b');
    const c1 = gate(log, 'c1');
    const c2 = gate(log, 'c2');
    q.add('a', a.job);
    q.add('b', b.job);
    q.add('c', c1.job);
    q.add('c', c2.job); // added again while waiting: the new job, in the same place
    expect(log).toEqual(['a', 'b']);
    expect([q.running, q.waiting]).toEqual([2, 1]);
    a.release();
    await tick();
    expect(log).toEqual(['a', 'b', 'c2']);
    b.release();
    c2.release();
    await tick();
    expect([q.running, q.waiting]).toEqual([0, 0]);
  });

  it('starts nothing while held: jobs already out go on, the rest follow once the work has settled', async () => {
    const log: string[] = [];
    const q = new JobQueue(2);
    const a = gate(log, 'a');
    q.add('a', a.job);
    let finishWork = (_v: string) => {};
    let settle = () => {};
    const held = q.whileHeld(
      () => new Promise<string>((r) => (finishWork = r)),
      () => new Promise<void>((r) => (settle = r)),
    );
    const b = gate(log, 'b');
    const c = gate(log, 'c');
    q.add('b', b.job);
    a.release();
    await tick();
    q.add('c', c.job);
    expect(log).toEqual(['a']); // b and c wait, although a slot is free
    finishWork('plan');
    await tick();
    expect(log).toEqual(['a']); // the work is done but not yet painted
    settle();
    expect(await held).toBe('plan');
    expect(log).toEqual(['a', 'b', 'c']);
  });

  it('lets go when the work fails', async () => {
    const log: string[] = [];
    const q = new JobQueue(1);
    await expect(q.whileHeld(() => Promise.reject(new Error('no plan')))).rejects.toThrow('no plan');
    q.add('a', gate(log, 'a').job);
    expect(log).toEqual(['a']);
  });
});
