// Which bars the timeline draws for a plan's steps. vis-timeline measures every bar in view (a
// forced layout per vehicle row, ~3 ms a bar on the shared machine), so a large plan is drawn with
// fewer bars: a move is the lead-in of the task bar that follows it, and a vehicle's back-to-back
// communicate steps (the reports at the depot, one per task) are one bar.
import type { PlanStep } from '../api/models';

// Above this many steps a plan's timeline is compact (the same threshold as the canvas routes):
// smaller plans keep one bar per step, with their classes (act-move, ...) for styling and the tests.
export const COMPACT_STEPS = 400;

// steps this close (s) count as back to back
const JOIN_S = 1;

export interface Bar {
  /** indexes into plan.steps, in time order */
  steps: number[];
  vehicle: string;
  /** the action the bar is coloured by (a folded move takes its task's) */
  action: string;
  /** the task a click selects: none for a bar of several communicate steps */
  task: string | null;
  start_s: number;
  end_s: number;
  /** seconds of move at the bar's start (0: no move folded in) */
  lead_s: number;
}

function single(s: PlanStep, i: number): Bar {
  return { steps: [i], vehicle: s.vehicle, action: s.action, task: s.task ?? null, start_s: s.start_s, end_s: s.start_s + s.duration_s, lead_s: 0 };
}

/** The timeline's bars for `steps`: one a step, or (compact) moves folded and communicates joined. */
export function timelineBars(steps: readonly PlanStep[], compact: boolean): Bar[] {
  if (!compact) return steps.map(single);
  const byVehicle = new Map<string, number[]>();
  steps.forEach((s, i) => {
    const list = byVehicle.get(s.vehicle);
    if (list) list.push(i);
    else byVehicle.set(s.vehicle, [i]);
  });
  const out: Bar[] = [];
  for (const idx of byVehicle.values()) {
    idx.sort((a, b) => steps[a].start_s - steps[b].start_s || a - b);
    for (let k = 0; k < idx.length; k++) {
      const i = idx[k];
      const s = steps[i];
      const next = k + 1 < idx.length ? steps[idx[k + 1]] : null;
      if (
        s.action === 'move' &&
        next &&
        (next.action === 'survey' || next.action === 'sample') &&
        next.task &&
        (!s.task || s.task === next.task) &&
        next.start_s - (s.start_s + s.duration_s) <= JOIN_S
      ) {
        out.push({ ...single(next, idx[k + 1]), steps: [i, idx[k + 1]], start_s: s.start_s, lead_s: next.start_s - s.start_s });
        k++;
        continue;
      }
      if (s.action === 'communicate') {
        const bar = single(s, i);
        while (k + 1 < idx.length) {
          const n = steps[idx[k + 1]];
          if (n.action !== 'communicate' || n.start_s - bar.end_s > JOIN_S) break;
          bar.steps.push(idx[k + 1]);
          bar.end_s = Math.max(bar.end_s, n.start_s + n.duration_s);
          k++;
        }
        if (bar.steps.length > 1) bar.task = null;
        out.push(bar);
        continue;
      }
      out.push(single(s, i));
    }
  }
  return out;
}
