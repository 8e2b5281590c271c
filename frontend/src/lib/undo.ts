// A bounded undo/redo stack of immutable snapshots (the whole mission document).

export class UndoStack<T> {
  private past: { label: string; value: T }[] = [];
  private future: { label: string; value: T }[] = [];
  constructor(private readonly limit = 200) {}

  /** Record `before` (the state prior to a change called `label`); clears the redo side. */
  push(before: T, label: string): void {
    this.past.push({ label, value: before });
    if (this.past.length > this.limit) this.past.shift();
    this.future = [];
  }

  /** Returns the state to go back to, given the current one, or null when nothing to undo. */
  undo(current: T): { value: T; label: string } | null {
    const prev = this.past.pop();
    if (!prev) return null;
    this.future.push({ label: prev.label, value: current });
    return prev;
  }

  redo(current: T): { value: T; label: string } | null {
    const next = this.future.pop();
    if (!next) return null;
    this.past.push({ label: next.label, value: current });
    return next;
  }

  clear(): void {
    this.past = [];
    this.future = [];
  }

  get canUndo(): boolean {
    return this.past.length > 0;
  }
  get canRedo(): boolean {
    return this.future.length > 0;
  }
  get undoLabel(): string | null {
    return this.past.length ? this.past[this.past.length - 1].label : null;
  }
  get redoLabel(): string | null {
    return this.future.length ? this.future[this.future.length - 1].label : null;
  }
}
