// Collapsible side panels: a tab on each edge of the map (and the [ and ] keys) hides or shows
// the left (mission, fleet, tasks) and right (plan, execution) columns; remembered in this browser.
import { PANELS_KEY, type PanelState, parsePanelState, togglePanel } from '../lib/panels';
import { h } from '../ui';

export interface PanelToggles {
  toggle: (side: keyof PanelState, collapsed?: boolean) => void;
  state: () => PanelState;
}

const LABEL: Record<keyof PanelState, string> = { left: 'mission, fleet and tasks', right: 'plan and execution' };

export function initPanelToggles(layout: HTMLElement, center: HTMLElement, onResize: () => void): PanelToggles {
  let state: PanelState;
  try {
    state = parsePanelState(localStorage.getItem(PANELS_KEY));
  } catch {
    state = parsePanelState(null);
  }
  const mk = (side: keyof PanelState) => {
    const b = h('button', { class: `panel-toggle panel-toggle-${side}`, type: 'button', 'data-testid': `toggle-${side}`, 'aria-controls': side });
    b.addEventListener('click', () => toggle(side));
    return b;
  };
  const buttons = { left: mk('left'), right: mk('right') };
  center.append(buttons.left, buttons.right);

  const apply = () => {
    for (const side of ['left', 'right'] as const) {
      const collapsed = state[side];
      layout.classList.toggle(`${side}-collapsed`, collapsed);
      const aside = document.getElementById(side);
      if (aside) aside.hidden = collapsed;
      const b = buttons[side];
      const arrow = (side === 'left') !== collapsed ? '◀' : '▶';
      b.textContent = arrow;
      b.setAttribute('aria-expanded', String(!collapsed));
      b.dataset.collapsed = String(collapsed);
      b.title = `${collapsed ? 'Show' : 'Hide'} the ${LABEL[side]} panel (${side === 'left' ? '[' : ']'})`;
      b.setAttribute('aria-label', b.title);
    }
    // the map and the timeline must measure their new width
    onResize();
  };

  const toggle = (side: keyof PanelState, collapsed?: boolean) => {
    state = togglePanel(state, side, collapsed);
    try {
      localStorage.setItem(PANELS_KEY, JSON.stringify(state));
    } catch {
      /* not kept */
    }
    apply();
  };

  apply();
  return { toggle, state: () => ({ ...state }) };
}
