// Vehicles panel: the real vehicles heard on the server's IMC link (name, address, last heard,
// mode, plan state), each plan vehicle bound to one of them, dispatch to them behind a
// confirmation naming every vehicle and the plan, the server's refusal in its own words with
// "Send again", and stop per vehicle or for all.
import { ApiError, api } from '../api/client';
import type { PreflightReport, SystemView } from '../api/messages';
import { abort, dispatchFleet } from '../execution';
import { fmtNum } from '../lib/format';
import { store } from '../state';
import { heardAgo } from '../systems';
import { clear, confirmDialog, h, section, setOperatorControls, toast } from '../ui';

/** The plan's vehicles that have something to do, in the mission's order. */
function planVehicles(): string[] {
  const plan = store.plan;
  if (!plan || plan.status !== 'solved') return [];
  const used = new Set(plan.steps.map((s) => s.vehicle));
  const order = (store.planMission ?? store.mission).vehicles.map((v) => v.id).filter((id) => used.has(id));
  return [...order, ...[...used].filter((id) => !order.includes(id)).sort()];
}

function planState(s: SystemView): string {
  const p = s.plan;
  if (!p) return '—';
  const bits: string[] = [p.state];
  if (p.plan_id) bits.push(p.plan_id);
  if (p.man_id) bits.push(`at ${p.man_id}`);
  if (p.progress != null && p.progress >= 0) bits.push(`${fmtNum(p.progress, 0)} %`);
  return bits.join(' · ');
}

export function initVehiclesPanel(host: HTMLElement): void {
  const list = h('div', { 'data-testid': 'systems' });
  const bindBox = h('div', { class: 'bindings', 'data-testid': 'bindings' });
  const sendBtn = h('button', { class: 'btn btn-primary op', type: 'button', 'data-testid': 'fleet-dispatch-button' }, 'Dispatch to the vehicles…');
  const errText = h('p', { 'data-testid': 'fleet-dispatch-error-text' });
  const retryBtn = h('button', { class: 'btn btn-small op', type: 'button', 'data-testid': 'fleet-dispatch-retry' }, 'Send again');
  const errBox = h('div', { class: 'fleet-error', 'data-testid': 'fleet-dispatch-error', role: 'alert', hidden: true }, h('b', {}, 'The server refused the dispatch:'), errText, retryBtn);
  const stopBox = h('div', { class: 'btn-row', 'data-testid': 'fleet-stop' });
  // what the vehicles' links said in the execution watched (dispatched, plan completed, failed,
  // contact lost ...): kept here, newest first, where a toast would be gone
  const saidBox = h('ul', { class: 'vehicle-notices small', 'data-testid': 'vehicle-notices' });

  host.append(
    section(
      'vehicles',
      'Real vehicles',
      list,
      h('h3', {}, 'Bind the plan’s vehicles'),
      bindBox,
      sendBtn,
      errBox,
      stopBox,
      saidBox,
    ),
  );

  let saidKey = '';
  const renderSaid = () => {
    const notices = store.exec?.notices ?? [];
    const key = `${store.exec?.id ?? ''}:${notices.length}:${notices[0]?.seq ?? ''}`;
    if (key === saidKey) return;
    saidKey = key;
    clear(saidBox);
    for (const n of notices.slice(0, 12)) {
      saidBox.append(h('li', { 'data-testid': `vehicle-notice-${n.kind}-${n.vehicle}`, class: `notice-${n.kind}` }, `${n.vehicle} (${n.system}): ${n.message}`));
    }
  };

  const renderList = () => {
    clear(list);
    const systems = store.systems;
    if (store.systemsError) {
      list.append(h('p', { class: 'muted', 'data-testid': 'systems-empty' }, `No vehicles: ${store.systemsError}.`));
      return;
    }
    if (!systems.length) {
      list.append(
        h(
          'p',
          { class: 'muted', 'data-testid': 'systems-empty' },
          'No vehicles heard. The server takes IMC only from the peers it is given: set PIERSIDE_IMC_PEERS to the vehicles’ host:port (comma-separated, e.g. 127.0.0.1:6002) and restart the server; PIERSIDE_IMC_BIND is where it listens (default 127.0.0.1:6001).',
        ),
      );
      return;
    }
    list.append(
      h(
        'table',
        { class: 'grid', 'data-testid': 'systems-table' },
        h('thead', {}, h('tr', {}, h('th', {}, 'system'), h('th', {}, 'heard'), h('th', {}, 'mode'))),
        h(
          'tbody',
          {},
          // two rows a system: name, address, heard, mode; then its plan state across the panel
          // (in one row of five columns the narrow sidebar cut the mode and plan off)
          systems.flatMap((s) => [
            h(
              'tr',
              { 'data-testid': `system-${s.name}`, 'data-op-mode': s.op_mode ?? '', title: s.last_error ? `last error: ${s.last_error}` : '' },
              h('td', {}, h('strong', {}, s.name), h('br'), h('span', { class: 'mono small', 'data-testid': `system-address-${s.name}` }, s.address)),
              h('td', { class: 'num', 'data-testid': `system-heard-${s.name}` }, heardAgo(s.last_heard_s)),
              h('td', { 'data-testid': `system-mode-${s.name}` }, `${s.op_mode ?? '—'}${s.last_error ? ' ⚠' : ''}`),
            ),
            h('tr', { class: 'system-plan-row' }, h('td', { colspan: 3, class: 'small', 'data-testid': `system-plan-${s.name}` }, planState(s))),
          ]),
        ),
      ),
    );
  };

  // the selects are rebuilt only when what they offer changes, so an open one stays open
  let bindKey = '';
  const renderBindings = () => {
    const vehicles = planVehicles();
    const names = store.systems.map((s) => s.name).sort();
    const key = JSON.stringify([vehicles, names, store.bindings, store.plan?.id ?? null]);
    if (key === bindKey) return;
    bindKey = key;
    clear(bindBox);
    if (!vehicles.length) {
      bindBox.append(h('p', { class: 'muted' }, 'Plan the mission first: each of its vehicles is then bound to a system here.'));
      return;
    }
    for (const v of vehicles) {
      const bound = store.bindings[v] ?? '';
      const sel = h('select', { class: 'op', 'data-testid': `bind-${v}`, 'aria-label': `System for ${v}` }, h('option', { value: '' }, '— not bound —')) as HTMLSelectElement;
      for (const n of names) sel.append(h('option', { value: n }, n));
      if (bound && !names.includes(bound)) sel.append(h('option', { value: bound }, `${bound} (not heard)`));
      sel.value = bound;
      sel.addEventListener('change', () => store.bind(v, sel.value || null));
      bindBox.append(h('div', { class: 'bind-row' }, h('span', {}, v), sel));
    }
  };

  let stopKey = '';
  const renderStop = () => {
    const e = store.exec;
    const live = !!e && e.fleet === 'imc' && e.status === 'running';
    const key = live ? JSON.stringify([e.id, Object.keys(e.vehicles).sort(), store.readOnly, store.serverDown]) : '';
    if (key === stopKey) return;
    stopKey = key;
    clear(stopBox);
    if (!e || !live) return;
    for (const v of Object.keys(e.vehicles).sort()) {
      const b = h('button', { class: 'btn btn-small btn-danger op', type: 'button', 'data-testid': `fleet-stop-${v}` }, `Stop ${v}`);
      b.addEventListener('click', async () => {
        if (await confirmDialog(`Stop ${v} (execution ${e.id})? The other vehicles go on.`, 'Stop', true)) void abort([v]);
      });
      stopBox.append(b);
    }
    const all = h('button', { class: 'btn btn-small btn-danger op', type: 'button', 'data-testid': 'fleet-stop-all' }, 'Stop all');
    all.addEventListener('click', async () => {
      if (await confirmDialog(`Stop every vehicle of execution ${e.id}?`, 'Stop all', true)) void abort();
    });
    stopBox.append(all);
    // a stop cannot reach the vehicles while the server does not answer: said, and off until it is back
    setOperatorControls(stopBox, !store.readOnly && !store.serverDown);
    if (store.serverDown) for (const b of stopBox.querySelectorAll('button')) b.title = 'the server does not answer';
  };

  const sync = () => {
    setOperatorControls(host.querySelector('#panel-vehicles') ?? host, !store.readOnly);
    const running = !!store.exec && store.exec.status === 'running';
    sendBtn.disabled = store.readOnly || store.serverDown || running || !planVehicles().length;
    retryBtn.disabled = store.readOnly || store.serverDown || running;
  };

  const send = async () => {
    const plan = store.plan;
    const vehicles = planVehicles();
    const unbound = vehicles.filter((v) => !store.bindings[v]);
    if (!plan || !vehicles.length) return toast('Dispatch needs a solved plan.', 'warn');
    if (unbound.length) return toast(`Bind every vehicle of the plan first: ${unbound.join(', ')} ${unbound.length > 1 ? 'are' : 'is'} not bound.`, 'warn');
    const binding = Object.fromEntries(vehicles.map((v) => [v, store.bindings[v]]));
    // the pre-flight checklist first, computed by the server from the plan and each vehicle's messages
    // (the server checks again on the dispatch itself: a checklist it cannot give here, e.g. no IMC
    // link, is said in the confirmation and the dispatch brings the server's own refusal)
    let report: PreflightReport | null = null;
    let unchecked = '';
    try {
      report = await api.preflight(plan.id, { fleet: 'imc', vehicles: binding });
    } catch (e) {
      if (e instanceof ApiError && e.status === 401) return void toast('Log in with the operator token to dispatch.', 'warn');
      unchecked = e instanceof ApiError ? e.detail : String(e);
    }
    const checklist = h('div', { class: 'preflight', 'data-testid': 'preflight' }, report
      ? report.vehicles.map((pv) =>
        h('div', { class: 'preflight-vehicle' },
          h('strong', {}, `${pv.vehicle} → ${pv.system}: ${pv.status}`),
          h('ul', {}, pv.items.map((it) => h('li', { class: `preflight-${it.status}`, 'data-testid': `preflight-${pv.vehicle}-${it.item}` },
            `${it.status === 'pass' ? '✓' : it.status === 'fail' ? '✗' : it.status === 'warn' ? '⚠' : '–'} ${it.item}: ${it.message}`)))))
      : h('p', { class: 'preflight-warn' }, `No pre-flight checklist: ${unchecked}`));
    if (report?.status === 'fail') {
      errText.textContent = `Pre-flight failed, not dispatched: ${report.failures.join('; ')}`;
      errBox.hidden = false;
      await confirmDialog(h('div', {}, h('p', {}, 'Pre-flight failed: the plan is not sent.'), checklist), 'Close');
      return;
    }
    const warn = report?.status === 'warn';
    const message = h(
      'div',
      { 'data-testid': 'fleet-confirm-text' },
      h('p', {}, `Send plan ${plan.id} (mission ${plan.mission_id}, makespan ${Math.round(plan.makespan_s ?? 0)} s) to the real vehicles?`),
      h('ul', {}, vehicles.map((v) => h('li', { 'data-testid': `fleet-confirm-${v}` }, `${v} → ${binding[v]}`))),
      checklist,
      h('p', {}, warn
        ? `Dispatching confirms the ${report?.warnings.length ?? 0} warning(s) above, recorded in the execution's events.`
        : 'Each vehicle starts its part of the plan at once, timed by its own clock.'),
    );
    if (!(await confirmDialog(message, warn ? 'Confirm warnings and dispatch' : 'Dispatch', true))) return;
    const confirmedBy = warn ? `console operator (${store.role})` : null;
    errBox.hidden = true;
    sendBtn.disabled = true;
    retryBtn.disabled = true;
    try {
      const r = await dispatchFleet(binding, confirmedBy);
      if (!r.ok) {
        // the server's own words (409: not heard, busy; 422: a vehicle unbound, ...)
        errText.textContent = r.detail;
        errBox.hidden = false;
      }
    } finally {
      sync();
    }
  };
  sendBtn.addEventListener('click', () => void send());
  retryBtn.addEventListener('click', () => void send());

  store.events.on('systems', () => {
    renderList();
    renderBindings();
  });
  store.events.on('bindings', renderBindings);
  store.events.on('plan', () => {
    renderBindings();
    sync();
  });
  store.events.on('exec', () => {
    renderStop();
    renderSaid();
    sync();
  });
  store.events.on('execTick', () => {
    renderStop();
    renderSaid();
  });
  store.events.on('role', () => {
    renderStop();
    sync();
  });
  store.events.on('server', () => {
    renderStop();
    sync();
  });
  renderList();
  renderBindings();
  sync();
}
