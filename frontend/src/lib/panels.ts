// Which side panels are collapsed, as kept in localStorage (pure: parse and toggle).
export interface PanelState {
  left: boolean;
  right: boolean;
}

export const PANELS_KEY = 'pierside.panels';

/** Reads the stored state; anything unreadable means both panels open. `true` = collapsed. */
export function parsePanelState(text: string | null | undefined): PanelState {
  if (!text) return { left: false, right: false };
  try {
    const o = JSON.parse(text) as Partial<Record<keyof PanelState, unknown>> | null;
    return { left: o?.left === true, right: o?.right === true };
  } catch {
    return { left: false, right: false };
  }
}

export function togglePanel(s: PanelState, side: keyof PanelState, collapsed?: boolean): PanelState {
  return { ...s, [side]: collapsed ?? !s[side] };
}
