// Mission panel: name, save (POST/PUT), new, settings, the stored missions (load, delete),
// validation problems from the server, and file import/export.
import type { MissionSummary } from '../api/models';
import { exportMission, exportTasks, importDepth, importKeepOut, importMission, importTasks } from '../importexport';
import { DEFAULT_SETTINGS, defaultMission } from '../lib/geo';
import { deleteMission, loadMission, missionEvents, missionList, refreshMissionList, saveMission } from '../missions';
import { store } from '../state';
import { clear, confirmDialog, h, numberInput, section, setOperatorControls } from '../ui';

export interface MissionDeps {
  importChart: () => void;
  /** shows a keep-out area on the map */
  zoomToKeepOut: (id: string) => void;
}

export function initMissionPanel(host: HTMLElement, deps: MissionDeps): void {
  const name = h('input', { class: 'op mission-name', 'data-testid': 'mission-name', 'aria-label': 'Mission name', maxlength: 200, spellcheck: 'false' }) as HTMLInputElement;
  const saveBtn = h('button', { class: 'btn btn-primary op', type: 'button', 'data-testid': 'save-button', title: 'Save (Ctrl+S)' }, 'Save');
  const newBtn = h('button', { class: 'btn op', type: 'button', 'data-testid': 'new-mission' }, 'New');
  const state = h('div', { class: 'mission-state', 'data-testid': 'mission-status' });
  const problems = h('ul', { class: 'problems', 'data-testid': 'validation-errors', hidden: true });
  const commS = numberInput({ class: 'op', min: 1, step: 10, value: 60, 'data-testid': 'settings-communicate' }, (v) => store.editMission('communicate time', (m) => (m.settings = { ...DEFAULT_SETTINGS, ...m.settings, communicate_s: v })));
  const sampleS = numberInput({ class: 'op', min: 1, step: 10, value: 60, 'data-testid': 'settings-sample' }, (v) => store.editMission('sample time', (m) => (m.settings = { ...DEFAULT_SETTINGS, ...m.settings, sample_s: v })));
  const margin = numberInput({ class: 'op', min: 0, max: 500, step: 1, value: 10, 'data-testid': 'settings-keepout-margin', title: 'How far transits keep from keep-out areas and shallow water' }, (v) =>
    store.editMission('keep-out margin', (m) => (m.settings = { ...DEFAULT_SETTINGS, ...m.settings, keep_out_margin_m: Math.max(0, Math.min(500, v)) })),
  );
  const chartBox = h('div', { class: 'chart-summary', 'data-testid': 'chart-summary' });
  const list = h('div', { class: 'mission-list', 'data-testid': 'mission-list' });
  const refresh = h('button', { class: 'btn btn-small', type: 'button', 'data-testid': 'missions-refresh' }, 'Refresh');

  const fileBtn = (label: string, testid: string, fn: () => void, op = true) => {
    const b = h('button', { class: `btn btn-small${op ? ' op' : ''}`, type: 'button', 'data-testid': testid }, label);
    b.addEventListener('click', fn);
    return b;
  };

  host.append(
    section(
      'mission',
      'Mission',
      h('label', { class: 'block' }, 'Name', name),
      h('div', { class: 'btn-row' }, saveBtn, newBtn),
      state,
      problems,
      h('details', { class: 'settings' }, h('summary', {}, 'Settings'), h('div', { class: 'row' }, h('label', {}, 'Communicate, s', commS), h('label', {}, 'Sample hold, s', sampleS), h('label', {}, 'Keep-out margin, m', margin))),
      h('details', { class: 'chart', open: true, 'data-testid': 'chart-details' }, h('summary', {}, 'Chart: keep-out areas and depth'), chartBox),
      h(
        'details',
        { class: 'files', open: true },
        h('summary', {}, 'Files'),
        h(
          'div',
          { class: 'btn-row' },
          fileBtn('Import mission', 'import-mission', () => void importMission()),
          fileBtn('Export mission', 'export-mission', exportMission, false),
          fileBtn('Import tasks', 'import-tasks', () => void importTasks()),
          fileBtn('Export tasks', 'export-tasks', exportTasks, false),
          fileBtn('Import keep-out areas', 'import-keepout', () => void importKeepOut()),
          fileBtn('Import depth', 'import-depth', () => void importDepth()),
          fileBtn('Add chart layer', 'import-chart', deps.importChart, false),
        ),
      ),
      h('details', { class: 'stored', open: true }, h('summary', {}, 'Stored missions ', refresh), list),
    ),
  );

  name.addEventListener('change', () => {
    const v = name.value.trim();
    if (!v) {
      name.value = store.mission.name;
      return;
    }
    store.editMission('rename mission', (m) => (m.name = v));
  });
  saveBtn.addEventListener('click', () => void saveMission());
  newBtn.addEventListener('click', async () => {
    if (store.dirty && store.mission.tasks.length && !(await confirmDialog('Start a new mission? Unsaved changes to this one are lost (Ctrl+Z brings them back).', 'New mission'))) return;
    store.setMission(defaultMission(), null, { saved: false, label: 'new mission', keepUndo: true });
    store.setPlan(null, null);
    store.setCompare(null);
  });
  refresh.addEventListener('click', (e) => {
    e.preventDefault();
    void refreshMissionList();
  });

  const renderState = () => {
    const m = store.mission;
    if (document.activeElement !== name) name.value = m.name;
    commS.value = String(m.settings?.communicate_s ?? 60);
    sampleS.value = String(m.settings?.sample_s ?? 60);
    margin.value = String(m.settings?.keep_out_margin_m ?? 10);
    const id = store.missionId;
    state.textContent = id ? (store.dirty ? `${id} · unsaved changes` : `${id} · saved`) : 'not saved yet';
    state.className = `mission-state${store.dirty ? ' dirty' : ''}`;
    state.dataset.missionId = id ?? '';
    state.dataset.dirty = String(store.dirty);
    document.title = `${store.dirty ? '• ' : ''}${m.name} — Pierside`;
  };

  const renderList = (items: MissionSummary[]) => {
    clear(list);
    if (!items.length) {
      list.append(h('p', { class: 'muted' }, 'No stored missions.'));
      return;
    }
    const rows = items.map((s) => {
      const load = h('button', { class: 'btn btn-small', type: 'button', 'data-testid': `mission-load-${s.id}` }, 'Load');
      load.addEventListener('click', async () => {
        if (store.dirty && store.mission.tasks.length && store.missionId !== s.id && !(await confirmDialog(`Load "${s.name}"? Unsaved changes to the current mission are lost.`, 'Load'))) return;
        await loadMission(s.id);
      });
      const del = h('button', { class: 'btn btn-small btn-danger op', type: 'button', 'data-testid': `mission-delete-${s.id}`, title: 'Delete from the server' }, '✕');
      del.addEventListener('click', () => void deleteMission(s.id));
      return h(
        'li',
        { class: s.id === store.missionId ? 'current' : '', 'data-testid': `mission-row-${s.id}` },
        h('span', { class: 'mname' }, s.name),
        h('span', { class: 'muted small' }, String(s.updated_at ?? s.created_at ?? '').replace('T', ' ').slice(0, 16)),
        load,
        del,
      );
    });
    list.append(h('ul', {}, rows));
    setOperatorControls(list, !store.readOnly);
  };

  // the chart: the depth the mission knows, its keep-out areas (reason, zoom, delete), the warnings
  let chartShown = '';
  const renderChart = (force = false) => {
    const m = store.mission;
    const c = store.chart;
    const key = JSON.stringify([m.keep_out ?? [], m.depth?.source ?? null, m.depth?.soundings?.length ?? 0, c?.warnings ?? [], c?.known ?? null, store.role]);
    if (!force && key === chartShown) return;
    chartShown = key;
    clear(chartBox);
    const n = m.depth?.soundings?.length ?? 0;
    const clearDepth = h('button', { class: 'btn btn-small btn-danger op', type: 'button', 'data-testid': 'depth-clear', title: 'Remove the soundings from the mission' }, '✕');
    clearDepth.addEventListener('click', () => store.editMission('remove the depth', (mm) => delete mm.depth));
    chartBox.append(
      h(
        'div',
        { class: 'depth-summary', 'data-testid': 'depth-summary', 'data-soundings': n },
        n
          ? h('span', {}, `Depth: ${n.toLocaleString('en')} soundings${c?.known ? `, ${c.min_m}–${c.max_m} m` : ''}`, m.depth?.source ? h('span', { class: 'muted small', title: m.depth.source }, ` · ${m.depth.source.length > 60 ? `${m.depth.source.slice(0, 60)}…` : m.depth.source}`) : null)
          : h('span', { class: 'muted' }, 'No depth: import a DUNE bathymetry (.ini) or XYZ soundings under Files.'),
        n ? clearDepth : null,
      ),
    );
    const zones = m.keep_out ?? [];
    if (!zones.length) chartBox.append(h('p', { class: 'muted small' }, 'No keep-out areas: draw one with ▨ Keep-out (K) or import a GeoJSON file.'));
    else
      chartBox.append(
        h(
          'ul',
          { class: 'keepout-list', 'data-testid': 'keepout-list' },
          zones.map((z) => {
            const id = z.id;
            const reason = h('input', { class: 'op keepout-reason', value: z.reason ?? '', maxlength: 200, 'data-testid': `keepout-reason-${id}`, 'aria-label': `Why ${id} is closed`, placeholder: 'reason' }) as HTMLInputElement;
            reason.addEventListener('change', () =>
              store.editMission(`reason of ${id}`, (mm) => {
                const x = mm.keep_out?.find((y) => y.id === id);
                if (x) x.reason = reason.value.trim().slice(0, 200);
              }),
            );
            const zoom = h('button', { class: 'btn btn-small', type: 'button', title: 'Show on the map', 'data-testid': `keepout-zoom-${id}` }, '◎');
            zoom.addEventListener('click', () => deps.zoomToKeepOut(id));
            const del = h('button', { class: 'btn btn-small btn-danger op', type: 'button', title: `Delete ${id}`, 'data-testid': `keepout-delete-${id}` }, '✕');
            del.addEventListener('click', () =>
              store.editMission(`delete keep-out area ${id}`, (mm) => {
                mm.keep_out = (mm.keep_out ?? []).filter((x) => x.id !== id);
                if (!mm.keep_out.length) delete mm.keep_out;
              }),
            );
            return h('li', { 'data-testid': `keepout-row-${id}` }, h('div', { class: 'keepout-head' }, h('span', { class: 'keepout-swatch', 'aria-hidden': 'true' }), h('span', { class: 'keepout-id' }, id), zoom, del), reason);
          }),
        ),
      );
    const warnings = c?.warnings ?? [];
    if (warnings.length)
      chartBox.append(
        h(
          'ul',
          { class: 'chart-warnings', 'data-testid': 'chart-warnings' },
          warnings.map((w) => h('li', { class: 'flag flag-warn', 'data-testid': `chart-warning-row-${w.task ?? w.vehicle ?? 'mission'}` }, `⚠ ${w.message}`)),
        ),
      );
    setOperatorControls(chartBox, !store.readOnly);
  };
  store.events.on('mission', () => renderChart());
  store.events.on('chart', () => renderChart());
  store.events.on('role', () => renderChart(true));
  renderChart(true);

  missionEvents.on('list', renderList);
  missionEvents.on('problems', (ps) => {
    clear(problems);
    problems.hidden = !ps.length;
    for (const p of ps) problems.append(h('li', {}, p));
  });
  store.events.on('mission', renderState);
  store.events.on('saved', renderState);
  store.events.on('role', () => {
    setOperatorControls(host, !store.readOnly);
    renderList(missionList);
  });
  renderState();
  renderList([]);
  setOperatorControls(host, !store.readOnly);
}
