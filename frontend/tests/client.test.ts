import { describe, expect, it } from 'vitest';
import { formatLoc, normaliseEngines, parseErrorBody } from '../src/api/client';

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

describe('engine lists', () => {
  it('accepts several shapes', () => {
    expect(normaliseEngines(['lpg', 'cpsat'])).toEqual({ engines: [{ name: 'lpg', available: true, description: undefined }, { name: 'cpsat', available: true, description: undefined }], auto: null });
    const b = normaliseEngines({ auto: 'lpg', engines: [{ name: 'lpg', available: true }, { name: 'optic', available: false }] });
    expect(b.auto).toBe('lpg');
    expect(b.engines.map((e) => [e.name, e.available])).toEqual([
      ['lpg', true],
      ['optic', false],
    ]);
    const c = normaliseEngines({ engines: { lpg: { available: true }, greedy: {} }, default: 'greedy' });
    expect(c.auto).toBe('greedy');
    expect(c.engines.map((e) => e.name)).toEqual(['lpg', 'greedy']);
  });
});
