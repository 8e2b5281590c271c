import { describe, expect, it } from 'vitest';
import { formatLoc, parseErrorBody } from '../src/api/client';

describe('API errors', () => {
  it('reads FastAPI validation errors', () => {
    const e = parseErrorBody(422, { detail: [{ loc: ['body', 'tasks', 0, 'payload'], msg: 'not in the catalogue', type: 'value_error' }] }, null);
    expect(e.status).toBe(422);
    expect(e.fields).toHaveLength(1);
    expect(e.detail).toBe('tasks[0].payload: not in the catalogue');
  });
  it('reads plain details and Retry-After', () => {
    const e = parseErrorBody(503, { detail: 'planner busy' }, '7');
    expect(e.detail).toBe('planner busy');
    expect(e.retryAfterS).toBe(7);
  });
  it('formats locations', () => {
    expect(formatLoc(['body', 'vehicles', 2, 'depot'])).toBe('vehicles[2].depot');
  });
});
