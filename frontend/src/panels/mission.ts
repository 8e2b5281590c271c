// Mission panel: name, save (POST/PUT), new, settings, the stored missions (load, delete),
// validation problems from the server, and file import/export.
import type { MissionSummary } from '../api/models';
import { exportMission, exportTasks, importMission, importTasks } from '../importexport';
import { defaultMission } from '../lib/geo';
import { deleteMission, loadMission, missionEvents, missionList, refreshMissionList, saveMission } from '../missions';
import { store } from '../state';
import { clear, confirmDialog, h, numberInput, section, setOperatorControls } from '../ui';

export function initMissionPanel(host: HTMLElement, deps: { importChart: () => void }): void {
  const name = h('input', { class: 'op mission-name', 'data-testid': 'mission-name', 'aria-label': 'Mission name', maxlength: 200, spellcheck: 'false' }) as HTMLInputElement;
  const saveBtn = h('button', { class: 'btn btn-primary op', type: 'button', 'data-testid': 'save-button', title: 'Save (Ctrl+S)' }, 'Save');
  const newBtn = h('button', { class: 'btn op', type: 'button', 'data-testid': 'new-mission' }, 'New');
  const state = h('div', { class: 'mission-state', 'data-testid': 'mission-status' });
  const problems = h('ul', { class: 'problems', 'data-testid': 'validation-errors', hidden: true });
  const commS = numberInput({ class: 'op', min: 1, step: 10, value: 60, 'data-testid': 'settings-communicate' }, (v) => store.editMission('communicate time', (m) => (m.settings = { ...(m.settings ?? { communicate_s: 60, sample_s: 60 }), communicate_s: v })));
  const sampleS = numberInput({ class: 'op', min: 1, step: 10, value: 60, 'data-testid': 'settings-sample' }, (v) => store.editMission('sample time', (m) => (m.settings = { ...(m.settings ?? { communicate_s: 60, sample_s: 60 }), sample_s: v })));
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
      h('details', { class: 'settings' }, h('summary', {}, 'Settings'), h('div', { class: 'row' }, h('label', {}, 'Communicate, s', commS), h('label', {}, 'Sample hold, s', sampleS))),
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
