import { describe, expect, it } from 'vitest';
import { UndoStack } from '../src/lib/undo';

describe('UndoStack', () => {
  it('undoes and redoes in order', () => {
    const u = new UndoStack<number>();
    let cur = 0;
    u.push(cur, 'a');
    cur = 1;
    u.push(cur, 'b');
    cur = 2;
    let r = u.undo(cur)!;
    expect(r.value).toBe(1);
    expect(r.label).toBe('b');
    cur = r.value;
    r = u.undo(cur)!;
    expect(r.value).toBe(0);
    cur = r.value;
    expect(u.undo(cur)).toBeNull();
    r = u.redo(cur)!;
    expect(r.value).toBe(1);
    cur = r.value;
    r = u.redo(cur)!;
    expect(r.value).toBe(2);
    expect(u.redo(r.value)).toBeNull();
  });

  it('a new change clears the redo side', () => {
    const u = new UndoStack<string>();
    u.push('x', 'one');
    const r = u.undo('y')!;
    expect(u.canRedo).toBe(true);
    u.push(r.value, 'two');
    expect(u.canRedo).toBe(false);
    expect(u.undoLabel).toBe('two');
  });

  it('is bounded', () => {
    const u = new UndoStack<number>(3);
    for (let i = 0; i < 10; i++) u.push(i, `s${i}`);
    let n = 0;
    let cur = 10;
    for (;;) {
      const r = u.undo(cur);
      if (!r) break;
      cur = r.value;
      n++;
    }
    expect(n).toBe(3);
    expect(cur).toBe(7);
  });
});
