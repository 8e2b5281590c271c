// Engine picker filled from GET /api/engines ("auto" first).
import { store } from '../state';
import { clear, h } from '../ui';

export function engineSelect(testid: string): HTMLSelectElement {
  const sel = h('select', { class: 'op', 'data-testid': testid, 'aria-label': 'Planning engine' }) as HTMLSelectElement;
  const fill = () => {
    const prev = sel.value || 'auto';
    clear(sel);
    const auto = store.engines.auto;
    sel.append(h('option', { value: 'auto' }, auto ? `auto (${auto})` : 'auto'));
    for (const e of store.engines.engines) {
      sel.append(h('option', { value: e.name, disabled: !e.available, title: e.description ?? '' }, `${e.name}${e.available ? '' : ' (not installed)'}`));
    }
    sel.value = [...sel.options].some((o) => o.value === prev) ? prev : 'auto';
  };
  store.events.on('engines', fill);
  fill();
  return sel;
}
