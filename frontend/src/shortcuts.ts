// Keyboard shortcuts for frequent actions, and the "?" help overlay.
import { h } from './ui';

export interface ShortcutActions {
  plan: () => void;
  drawArea: () => void;
  drawRect: () => void;
  drawPoint: () => void;
  drawKeepOut: () => void;
  editMode: () => void;
  dragMode: () => void;
  removeMode: () => void;
  deleteSelected: () => void;
  save: () => void;
  undo: () => void;
  redo: () => void;
  escape: () => void;
  fitTasks: () => void;
  home: () => void;
  fitTimeline: () => void;
  toggleLeft: () => void;
  toggleRight: () => void;
}

export const SHORTCUTS: [string, string][] = [
  ['P', 'Plan the mission (saves first)'],
  ['D', 'Draw a survey area (polygon): click the corners, click the first one to close'],
  ['R', 'Draw a rectangular survey area: click one corner, then the opposite corner'],
  ['C', 'Drop a contact (sample point), also a phase-2 contact during execution'],
  ['K', 'Draw a keep-out area (no vehicle may enter it): click the corners, click the first one to close, then say why'],
  ['E', 'Edit shapes: drag corners, click a midpoint to add one, right-click a corner to remove it'],
  ['M', 'Move shapes and contacts'],
  ['X', 'Delete mode: click shapes to delete them'],
  ['Delete', 'Delete the selected task'],
  ['Ctrl+S', 'Save the mission'],
  ['Ctrl+Z', 'Undo'],
  ['Ctrl+Shift+Z / Ctrl+Y', 'Redo'],
  ['F', 'Fit the map to the tasks'],
  ['H', 'Back to the harbour'],
  ['T', 'Fit the timeline to the plan'],
  ['[', 'Hide or show the left panel (mission, fleet, tasks)'],
  [']', 'Hide or show the right panel (plan, execution)'],
  ['Esc', 'Stop drawing / leave the current mode'],
  ['?', 'Show or hide this help'],
];

let overlay: HTMLElement | null = null;

export function toggleHelp(show?: boolean): void {
  if (!overlay) {
    const close = h('button', { class: 'btn', type: 'button', 'data-testid': 'help-close' }, 'Close (Esc)');
    overlay = h(
      'div',
      { class: 'help-backdrop', 'data-testid': 'help-overlay', hidden: true },
      h(
        'div',
        { class: 'help', role: 'dialog', 'aria-label': 'Keyboard shortcuts' },
        h('h2', {}, 'Keyboard shortcuts'),
        h('table', { class: 'grid' }, h('tbody', {}, SHORTCUTS.map(([k, v]) => h('tr', {}, h('th', {}, h('kbd', {}, k)), h('td', {}, v))))),
        h('p', { class: 'muted' }, 'Touchpad: two-finger scroll zooms the map; drag to pan. On the timeline, scroll zooms and drag pans.'),
        close,
      ),
    );
    close.addEventListener('click', () => toggleHelp(false));
    overlay.addEventListener('click', (e) => {
      if (e.target === overlay) toggleHelp(false);
    });
    document.body.append(overlay);
  }
  overlay.hidden = show === undefined ? !overlay.hidden : !show;
}

function typing(e: KeyboardEvent): boolean {
  const t = e.target as HTMLElement | null;
  if (!t) return false;
  const tag = t.tagName;
  return tag === 'INPUT' || tag === 'TEXTAREA' || tag === 'SELECT' || t.isContentEditable;
}

export function installShortcuts(a: ShortcutActions): void {
  document.addEventListener('keydown', (e) => {
    if (document.querySelector('.modal-backdrop')) return;
    const ctrl = e.ctrlKey || e.metaKey;
    const key = e.key;
    if (ctrl && (key === 's' || key === 'S')) {
      e.preventDefault();
      a.save();
      return;
    }
    if (key === 'Escape') {
      if (overlay && !overlay.hidden) toggleHelp(false);
      else a.escape();
      return;
    }
    if (typing(e)) return;
    if (ctrl && (key === 'z' || key === 'Z')) {
      e.preventDefault();
      if (e.shiftKey) a.redo();
      else a.undo();
      return;
    }
    if (ctrl && (key === 'y' || key === 'Y')) {
      e.preventDefault();
      a.redo();
      return;
    }
    // [ and ] need AltGr on many layouts (Portuguese among them), which Windows reports as Ctrl+Alt
    const altGr = e.getModifierState?.('AltGraph') ?? false;
    if ((key === '[' || key === ']') && (altGr || (!ctrl && !e.altKey))) {
      e.preventDefault();
      if (key === '[') a.toggleLeft();
      else a.toggleRight();
      return;
    }
    if (ctrl || e.altKey) return;
    switch (key) {
      case '?':
        toggleHelp();
        break;
      case 'p':
      case 'P':
        a.plan();
        break;
      case 'd':
      case 'D':
        a.drawArea();
        break;
      case 'r':
      case 'R':
        a.drawRect();
        break;
      case 'c':
      case 'C':
        a.drawPoint();
        break;
      case 'k':
      case 'K':
        a.drawKeepOut();
        break;
      case 'e':
      case 'E':
        a.editMode();
        break;
      case 'm':
      case 'M':
        a.dragMode();
        break;
      case 'x':
      case 'X':
        a.removeMode();
        break;
      case 'Delete':
      case 'Backspace':
        a.deleteSelected();
        break;
      case 'f':
      case 'F':
        a.fitTasks();
        break;
      case 'h':
      case 'H':
        a.home();
        break;
      case 't':
      case 'T':
        a.fitTimeline();
        break;
      default:
        return;
    }
    e.preventDefault();
  });
}
