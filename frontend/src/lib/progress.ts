// The solve's progress stream (ws/missions/{id}/progress), read one message at a time. Pure, so
// every message type the server sends can be checked in a unit test; the switch is exhaustive
// over the server's progress messages, so a new one fails the type check here.
import type { ProgressMessage } from '../api/messages';

export interface PlanProgress {
  engine: string;
  t_s: number;
  makespan_s: number;
}

export interface ProgressStep {
  /** the plan being solved by this console (the first `started` after it asked) */
  solving: string | null;
  /** a better plan found by that solve, to draw */
  point: PlanProgress | null;
  /** the solve is over (its plan comes with the POST's answer) */
  over: boolean;
  known: boolean;
}

export function progressStep(msg: ProgressMessage, solving: string | null): ProgressStep {
  switch (msg.type) {
    case 'started':
      return { solving: solving ?? msg.plan_id, point: null, over: false, known: true };
    case 'progress': {
      // another console's solve of the same mission is not ours to draw
      if (solving && msg.plan_id !== solving) return { solving, point: null, over: false, known: true };
      const point = Number.isFinite(msg.makespan_s) ? { engine: msg.engine, t_s: msg.t_s, makespan_s: msg.makespan_s } : null;
      return { solving: solving ?? msg.plan_id, point, over: false, known: true };
    }
    case 'done':
      return { solving, point: null, over: msg.plan_id === solving, known: true };
    default: {
      const unknown: never = msg;
      console.warn('progress stream: unknown message', unknown);
      return { solving, point: null, over: false, known: false };
    }
  }
}
