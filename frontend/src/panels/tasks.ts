// Tasks panel: survey areas and contacts with their payload, live coverage figures, and flags
// (payload nobody in the fleet carries, infeasible by the last diagnosis).
import type { Mission, Task } from '../api/models';
import { coverage } from '../coverage';
import { warningsFor } from '../lib/chart';
import { payloadColor } from '../lib/colors';
import { fmtArea, fmtDistance, fmtDuration, fmtNum } from '../lib/format';
import { ID_RE, fleetPayloads, usedIds } from '../lib/geo';
import { store } from '../state';
import { clear, h, section, setOperatorControls, toast } from '../ui';

// Above this many tasks the list builds a row's controls only when the row comes near the view: the
// 1,000 rows of a large mission, each with its payload menu, took a quarter of a second to build and
// made every layout of the page slower. Smaller missions build every row at once.
export const LAZY_ROWS = 200;

export interface TasksDeps {
  zoomTo: (id: string) => void;
  setCoverageVisible: (v: boolean) => void;
}

function infeasibleReasons(): Map<string, string[]> {
  const out = new Map<string, string[]>();
  const p = store.plan;
  if (!p || p.status === 'solved' || !p.diagnosis) return out;
  for (const t of p.diagnosis.infeasible_tasks) out.set(t, []);
  for (const i of p.diagnosis.issues) if (i.task) out.set(i.task, [...(out.get(i.task) ?? []), i.message]);
  return out;
}

function figures(t: Task): HTMLElement {
  const el = h('div', { class: 'task-figures', 'data-testid': `task-figures-${t.id}` });
  fillFigures(el, t);
  return el;
}

function fillFigures(el: HTMLElement, t: Task): void {
  clear(el);
  if (t.type === 'sample') {
    const d = t.duration_s ?? store.mission.settings?.sample_s ?? 60;
    el.append(h('span', {}, `hold ${fmtDuration(d)} at ${t.point[1].toFixed(5)}, ${t.point[0].toFixed(5)}`));
    return;
  }
  const e = coverage.entries.get(t.id);
  const r = e?.result;
  const cell = (label: string, value: string, testid: string) => h('span', { class: 'fig' }, h('small', {}, label), h('b', { 'data-testid': `${testid}-${t.id}` }, value));
  el.append(
    cell('area', fmtArea(r?.area_m2 ?? e?.localAreaM2), 'task-area-m2'),
    cell('path', r ? fmtDistance(r.path_length_m) : e?.pending ? '…' : '—', 'task-path-length'),
    cell('spacing', r ? `${fmtNum(r.spacing_m, 1)} m` : e?.pending ? '…' : '—', 'task-spacing'),
    cell('lines', r ? String(r.lines) : e?.pending ? '…' : '—', 'task-lines'),
    cell('duration', r ? fmtDuration(r.duration_s) : e?.pending ? '…' : '—', 'task-duration-est'),
  );
  if (e?.error) el.append(h('span', { class: 'muted small', 'data-testid': `task-coverage-error-${t.id}` }, `estimate unavailable: ${e.error}`));
  else if (e) el.append(h('span', { class: 'muted small' }, `at ${fmtNum(e.speed_mps, 1)} m/s`));
}

export function initTasksPanel(host: HTMLElement, deps: TasksDeps): void {
  const summary = h('p', { class: 'muted', 'data-testid': 'tasks-summary' });
  const warning = h('div', { class: 'warning', 'data-testid': 'tasks-warning', hidden: true });
  const list = h('ol', { class: 'task-list', 'data-testid': 'task-list' });
  const covToggle = h('input', { type: 'checkbox', checked: true, 'data-testid': 'toggle-coverage-lines' }) as HTMLInputElement;
  covToggle.addEventListener('change', () => deps.setCoverageVisible(covToggle.checked));
  const hint = h('p', { class: 'muted small' }, 'Draw with the toolbar: D area, R rectangle, C contact. Click a task to select it; Delete removes it.');
  host.append(section('tasks', 'Tasks', summary, warning, list, h('label', { class: 'toggle' }, covToggle, 'show coverage lines'), hint));

  // each task's figures element, for the coverage answers (hundreds of them on a large mission)
  const figureEls = new Map<string, HTMLElement>();
  // each task's badge for the chart's warnings (in a keep-out area, too shallow, mostly out of reach)
  const warnEls = new Map<string, HTMLElement>();
  const fillWarn = (id: string) => {
    const el = warnEls.get(id);
    if (!el) return;
    const ws = warningsFor(store.chart, id);
    el.hidden = !ws.length;
    el.dataset.kind = ws.map((w) => w.kind).join(' ');
    el.textContent = ws.map((w) => `⚠ ${w.message}`).join('\n');
  };
  // the diagnosis drawn last: a new plan re-renders the list only when it changes the flags
  let shownBad = '';
  // what every row needs from the mission, worked out once a render
  interface RowContext {
    m: Mission;
    cat: ReturnType<typeof store.fullCatalogue>;
    carried: Set<string>;
    bad: Map<string, string[]>;
  }
  // the row's controls, flags and figures (some 40 elements with the payload menu)
  const buildRow = (row: HTMLElement, t: Task, { m, cat, carried, bad }: RowContext) => {
    const id = t.id;
    const edit = (label: string, fn: (task: Task) => void) =>
      store.editMission(label, (mm) => {
        const x = mm.tasks.find((y) => y.id === id);
        if (x) fn(x);
      });

    const select = h('select', { class: 'op payload-select', 'data-testid': `task-payload-${id}`, 'aria-label': `Payload for ${id}` }) as HTMLSelectElement;
    const fleetGroup = h('optgroup', { label: 'Carried by the fleet' });
    const otherGroup = h('optgroup', { label: 'Not carried by any available vehicle' });
    const names = new Set([...Object.keys(cat), ...carried, t.payload]);
    for (const p of names) {
      const spec = cat[p];
      const opt = h('option', { value: p }, `${p}${spec ? ` — ${spec.swath_m} m swath, ${spec.power_w} W` : ' (unknown)'}${carried.has(p) ? '' : ' ⚠'}`);
      (carried.has(p) ? fleetGroup : otherGroup).append(opt);
    }
    if (fleetGroup.childElementCount) select.append(fleetGroup);
    if (otherGroup.childElementCount) select.append(otherGroup);
    select.value = t.payload;
    select.addEventListener('change', () => edit(`payload of ${id}`, (x) => (x.payload = select.value)));

    const idInput = h('input', { class: 'op task-id', value: id, 'data-testid': `task-id-${id}`, spellcheck: 'false', 'aria-label': 'Task id' }) as HTMLInputElement;
    idInput.addEventListener('change', () => {
      const nid = idInput.value.trim();
      if (nid === id) return;
      const used = usedIds(store.mission);
      used.delete(id.toLowerCase());
      if (!ID_RE.test(nid) || nid.length > 64 || used.has(nid.toLowerCase())) {
        toast(used.has(nid.toLowerCase()) ? `The id "${nid}" is already used.` : 'An id is letters, digits, "_", "." or "-", starting with a letter or digit.', 'warn');
        idInput.value = id;
        return;
      }
      if (store.editMission(`rename ${id} to ${nid}`, (mm) => {
        const x = mm.tasks.find((y) => y.id === id);
        if (x) x.id = nid;
      })) store.select(nid);
    });

    const del = h('button', { class: 'btn btn-small btn-danger op', type: 'button', 'data-testid': `task-delete-${id}`, title: `Delete ${id}` }, '✕');
    del.addEventListener('click', (e) => {
      e.stopPropagation();
      store.editMission(`delete ${id}`, (mm) => {
        mm.tasks = mm.tasks.filter((x) => x.id !== id);
      });
    });
    const zoom = h('button', { class: 'btn btn-small', type: 'button', title: 'Show on the map', 'data-testid': `task-zoom-${id}` }, '◎');
    zoom.addEventListener('click', (e) => {
      e.stopPropagation();
      store.select(id);
      deps.zoomTo(id);
    });

    const flags: HTMLElement[] = [];
    if (!carried.has(t.payload)) flags.push(h('div', { class: 'flag flag-warn', 'data-testid': `task-flag-${id}` }, `⚠ no available vehicle carries ${t.payload}`));
    const reasons = bad.get(id);
    if (reasons) flags.push(h('div', { class: 'flag flag-bad', 'data-testid': `task-infeasible-${id}` }, `✖ infeasible${reasons.length ? `: ${reasons.join('; ')}` : ''}`));

    let extra: HTMLElement | null = null;
    if (t.type === 'sample') {
      const dur = h('input', { type: 'number', class: 'op', min: 1, step: 10, value: t.duration_s ?? '', placeholder: String(m.settings?.sample_s ?? 60), 'data-testid': `task-duration-${id}` }) as HTMLInputElement;
      dur.addEventListener('change', () => {
        const v = dur.value.trim() === '' ? null : Number(dur.value);
        if (v !== null && !(v > 0)) return toast('The hold time must be above 0 s.', 'warn');
        edit(`hold time of ${id}`, (x) => {
          if (x.type !== 'sample') return;
          if (v === null) delete x.duration_s;
          else x.duration_s = v;
        });
      });
      extra = h('label', { class: 'inline' }, 'hold, s', dur);
    }

    const warnEl = h('div', { class: 'flag flag-warn chart-warn', 'data-testid': `task-chart-warning-${id}`, hidden: true });
    warnEls.set(id, warnEl);
    fillWarn(id);
    const figureEl = figures(t);
    figureEls.set(id, figureEl);
    row.className = `task-row${store.selected === id ? ' selected' : ''}${reasons ? ' infeasible' : ''}`;
    row.replaceChildren(
      h('div', { class: 'task-head' }, h('span', { class: 'task-kind', style: `color:${payloadColor(t.payload)}`, title: t.type }, t.type === 'survey' ? '▰' : '●'), idInput, zoom, del),
      h('div', { class: 'task-payload' }, select, extra),
      ...flags,
      warnEl,
      figureEl,
    );
    setOperatorControls(row, !store.readOnly);
  };

  // a mission of more than LAZY_ROWS tasks builds a row when it comes within a screen of the view
  const pending = new Map<Element, () => void>();
  const rowsInView = new IntersectionObserver(
    (entries) => {
      for (const e of entries) {
        if (!e.isIntersecting) continue;
        const fill = pending.get(e.target);
        pending.delete(e.target);
        rowsInView.unobserve(e.target);
        fill?.();
      }
    },
    { rootMargin: '100% 0px' },
  );
  const render = () => {
    const m = store.mission;
    const cat = store.fullCatalogue();
    const carried = fleetPayloads(m);
    const bad = infeasibleReasons();
    shownBad = JSON.stringify([...bad]);
    rowsInView.disconnect();
    pending.clear();
    clear(list);
    figureEls.clear();
    warnEls.clear();
    const areas = m.tasks.filter((t) => t.type === 'survey').length;
    summary.textContent = m.tasks.length ? `${m.tasks.length} task(s): ${areas} survey area(s), ${m.tasks.length - areas} contact(s).` : 'No tasks yet: draw a survey area or a contact on the map.';
    const uncovered = m.tasks.filter((t) => !carried.has(t.payload));
    warning.hidden = uncovered.length === 0;
    warning.textContent = uncovered.length
      ? `⚠ ${uncovered.length} task(s) need a payload no available vehicle carries: ${uncovered.map((t) => `${t.id} (${t.payload})`).join(', ')}. Planning will report them as infeasible.`
      : '';

    const ctx: RowContext = { m, cat, carried, bad };
    const lazy = m.tasks.length > LAZY_ROWS;
    for (const t of m.tasks) {
      const reasons = bad.get(t.id);
      const row = h('li', { class: `task-row${store.selected === t.id ? ' selected' : ''}${reasons ? ' infeasible' : ''}`, 'data-testid': `task-${t.id}`, 'data-task-id': t.id });
      row.addEventListener('click', () => store.select(t.id));
      if (lazy) {
        // a stand-in (kind and id) until the row comes near the view
        row.append(h('div', { class: 'task-head' }, h('span', { class: 'task-kind', style: `color:${payloadColor(t.payload)}`, title: t.type }, t.type === 'survey' ? '▰' : '●'), h('span', { class: 'task-id-text' }, t.id)));
        pending.set(row, () => buildRow(row, t, ctx));
        rowsInView.observe(row);
      } else buildRow(row, t, ctx);
      list.append(row);
    }
  };

  store.events.on('mission', () => {
    coverage.refresh();
    render();
  });
  store.events.on('plan', () => {
    if (JSON.stringify([...infeasibleReasons()]) !== shownBad) render();
  });
  store.events.on('role', render);
  store.events.on('catalogue', render);
  store.events.on('chart', () => {
    for (const id of warnEls.keys()) fillWarn(id);
  });
  store.events.on('selection', (id) => {
    list.querySelectorAll('.task-row').forEach((r) => r.classList.toggle('selected', (r as HTMLElement).dataset.taskId === id));
    if (id) list.querySelector(`[data-task-id="${CSS.escape(id)}"]`)?.scrollIntoView({ block: 'nearest' });
  });
  coverage.events.on('update', (id) => {
    const t = store.mission.tasks.find((x) => x.id === id);
    const el = figureEls.get(id);
    if (t && el) fillFigures(el, t);
  });
  coverage.refresh();
  render();
}
