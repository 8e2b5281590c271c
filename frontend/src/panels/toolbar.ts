// The drawing toolbar above the map: big labelled buttons (sunlight, touchpad).
import type { DrawMode } from '../map/drawing';
import { store } from '../state';
import { h, setOperatorControls } from '../ui';

export interface ToolbarActions {
  setMode: (m: DrawMode) => void;
  deleteSelected: () => void;
  undo: () => void;
  redo: () => void;
  fitTasks: () => void;
  help: () => void;
}

export function initToolbar(host: HTMLElement, a: ToolbarActions): void {
  const modeBtn = (mode: DrawMode, label: string, key: string, testid: string, title: string) => {
    const b = h('button', { class: 'tool op', type: 'button', 'data-testid': testid, 'data-mode': String(mode), title: `${title} (${key})`, 'aria-pressed': 'false' }, label, h('kbd', {}, key));
    b.addEventListener('click', () => a.setMode(mode));
    return b;
  };
  const plain = (label: string, testid: string, title: string, fn: () => void, op = true) => {
    const b = h('button', { class: `tool${op ? ' op' : ''}`, type: 'button', 'data-testid': testid, title }, label);
    b.addEventListener('click', fn);
    return b;
  };
  const undo = plain('↶ Undo', 'undo-button', 'Undo (Ctrl+Z)', a.undo);
  const redo = plain('↷ Redo', 'redo-button', 'Redo (Ctrl+Shift+Z)', a.redo);
  const bar = h(
    'div',
    { class: 'toolbar', role: 'toolbar', 'data-testid': 'toolbar' },
    modeBtn('polygon', '▰ Area', 'D', 'draw-area', 'Draw a survey area'),
    modeBtn('rectangle', '▭ Rect', 'R', 'draw-rect', 'Draw a rectangular survey area'),
    modeBtn('point', '● Contact', 'C', 'draw-point', 'Drop a contact'),
    modeBtn('keepout', '▨ Keep-out', 'K', 'draw-keepout', 'Draw a keep-out area: no vehicle may enter it (land, a pier, divers, a lane)'),
    h('span', { class: 'sep' }),
    modeBtn('edit', '✎ Edit', 'E', 'edit-mode', 'Edit corners'),
    modeBtn('drag', '✥ Move', 'M', 'drag-mode', 'Move shapes'),
    modeBtn('remove', '⌫ Erase', 'X', 'delete-mode', 'Click shapes to delete them'),
    plain('✕ Delete', 'delete-selected', 'Delete the selected task (Delete)', a.deleteSelected),
    h('span', { class: 'sep' }),
    undo,
    redo,
    plain('⤢ Fit', 'fit-tasks', 'Fit the map to the tasks (F)', a.fitTasks, false),
    plain('?', 'help-button', 'Keyboard shortcuts (?)', a.help, false),
  );
  host.append(bar);

  const sync = () => {
    setOperatorControls(bar, !store.readOnly);
    undo.disabled = store.readOnly || !store.undo.canUndo;
    redo.disabled = store.readOnly || !store.undo.canRedo;
    undo.title = store.undo.undoLabel ? `Undo ${store.undo.undoLabel} (Ctrl+Z)` : 'Undo (Ctrl+Z)';
    redo.title = store.undo.redoLabel ? `Redo ${store.undo.redoLabel} (Ctrl+Shift+Z)` : 'Redo (Ctrl+Shift+Z)';
  };
  store.events.on('drawMode', (m) => {
    bar.querySelectorAll<HTMLButtonElement>('button[data-mode]').forEach((b) => {
      const on = b.dataset.mode === String(m);
      b.classList.toggle('active', on);
      b.setAttribute('aria-pressed', String(on));
    });
  });
  store.events.on('mission', sync);
  store.events.on('role', sync);
  sync();
}
