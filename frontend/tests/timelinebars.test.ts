import { describe, expect, it } from 'vitest';
import type { PlanStep } from '../src/api/models';
import { timelineBars } from '../src/lib/timelinebars';

const step = (vehicle: string, action: string, start_s: number, duration_s: number, task: string | null = null): PlanStep => ({
  vehicle,
  action,
  task,
  from: `${vehicle}-a`,
  to: `${vehicle}-b`,
  start_s,
  duration_s,
  energy_wh: 1,
  path: null,
}) as PlanStep;

// two vehicles, steps interleaved as a plan lists them
const steps: PlanStep[] = [
  step('v1', 'move', 0, 100),
  step('v2', 'move', 0, 50),
  step('v1', 'survey', 100, 300, 'area-1'),
  step('v2', 'sample', 50, 60, 'contact-1'),
  step('v1', 'move', 400, 80),
  step('v1', 'communicate', 480, 60, 'area-1'),
  step('v1', 'communicate', 540, 60, 'area-2'),
  step('v1', 'communicate', 600.5, 60, 'area-3'),
  step('v2', 'move', 110, 20),
  step('v2', 'communicate', 200, 60, 'contact-1'),
];

describe('timeline bars', () => {
  it('draws one bar a step when not compact', () => {
    const bars = timelineBars(steps, false);
    expect(bars.map((b) => b.steps)).toEqual(steps.map((_, i) => [i]));
    expect(bars.every((b) => b.lead_s === 0)).toBe(true);
  });

  it('folds a move into the task bar after it and joins back-to-back communicates', () => {
    const bars = timelineBars(steps, true);
    const v1 = bars.filter((b) => b.vehicle === 'v1');
    expect(v1.map((b) => [b.action, b.task, b.steps])).toEqual([
      ['survey', 'area-1', [0, 2]],
      ['move', null, [4]], // followed by a communicate: stays a move
      ['communicate', null, [5, 6, 7]],
    ]);
    expect(v1[0]).toMatchObject({ start_s: 0, end_s: 400, lead_s: 100 });
    expect(v1[2]).toMatchObject({ start_s: 480, end_s: 660.5 });
  });

  it('keeps a lone communicate with its task and does not join steps with a gap', () => {
    const v2 = timelineBars(steps, true).filter((b) => b.vehicle === 'v2');
    expect(v2.map((b) => [b.action, b.task, b.steps])).toEqual([
      ['sample', 'contact-1', [1, 3]],
      ['move', null, [8]],
      ['communicate', 'contact-1', [9]],
    ]);
  });

  it('does not fold a move into a task it does not lead to', () => {
    const s = [step('v1', 'move', 0, 10, 'area-9'), step('v1', 'survey', 10, 5, 'area-1')];
    expect(timelineBars(s, true).map((b) => b.steps)).toEqual([[0], [1]]);
  });
});
