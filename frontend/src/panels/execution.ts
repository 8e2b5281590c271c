// Execution panel: dispatch (time scale, sea state, seed), live status, vehicles, alerts with a
// drift threshold, the discrepancy table, abort, and "replan from here" with phase-2 contacts.
import type { SeaState } from '../api/models';
import { abort, bringHome, detach, dispatch, hideProposal, replanTasks, showProposal, watch } from '../execution';
import { fmtClock, fmtNum } from '../lib/format';
import { proposalStale, proposalText } from '../lib/proposal';
import { store } from '../state';
import { api } from '../api/client';
import { clear, confirmDialog, h, reportError, section, setOperatorControls, toast } from '../ui';
import { engineSelect } from './engines';
import { replanWithConfirmation } from './replandialog';

export interface ExecDeps {
  drawContact: () => void;
  fitVehicles: () => void;
  setTrails: (v: boolean) => void;
}

export function initExecutionPanel(host: HTMLElement, deps: ExecDeps): void {
  const scale = h('input', { type: 'number', class: 'op', min: 1, max: 10000, step: 1, value: 60, 'data-testid': 'dispatch-time-scale', 'aria-label': 'Time scale' }) as HTMLInputElement;
  const sea = h('select', { class: 'op', 'data-testid': 'dispatch-sea', 'aria-label': 'Sea state' }, h('option', { value: 'calm' }, 'calm'), h('option', { value: 'realistic' }, 'realistic'), h('option', { value: 'rough' }, 'rough')) as HTMLSelectElement;
  sea.value = 'realistic';
  const seed = h('input', { type: 'number', class: 'op', step: 1, value: 1, 'data-testid': 'dispatch-seed', 'aria-label': 'Seed' }) as HTMLInputElement;
  const dispatchBtn = h('button', { class: 'btn btn-primary btn-big op', type: 'button', 'data-testid': 'dispatch-button' }, 'Dispatch');
  const status = h('div', { class: 'exec-status', 'data-testid': 'execution-status', 'data-status': 'idle' }, 'Not executing.');
  const tasksLeftLine = h('p', { class: 'exec-left', 'data-testid': 'execution-tasks-left', hidden: true });
  const stoppingLine = h('p', { class: 'flag flag-warn', 'data-testid': 'execution-stopping', hidden: true });
  // the vehicles that need the operator (a failed part, a stop) and what can be done for them
  const attention = h('div', { class: 'attention', 'data-testid': 'vehicle-attention', role: 'alert', hidden: true });
  const actions = h('div', { class: 'vehicle-actions', 'data-testid': 'vehicle-actions' });
  const abortBtn = h('button', { class: 'btn btn-danger op', type: 'button', 'data-testid': 'abort-button' }, 'Abort');
  const detachBtn = h('button', { class: 'btn btn-small', type: 'button', 'data-testid': 'detach-button', title: 'Stop watching this execution' }, 'Close');
  const followBtn = h('button', { class: 'btn btn-small', type: 'button', 'data-testid': 'follow-vehicles' }, 'Show fleet');
  const trails = h('input', { type: 'checkbox', checked: true, 'data-testid': 'toggle-trails' }) as HTMLInputElement;
  const watchId = h('input', { type: 'text', placeholder: 'execution id', 'data-testid': 'watch-id', spellcheck: 'false' }) as HTMLInputElement;
  const watchBtn = h('button', { class: 'btn btn-small', type: 'button', 'data-testid': 'watch-button' }, 'Watch');
  const execList = h('ul', { class: 'exec-list', 'data-testid': 'execution-list' });
  const execListBtn = h('button', { class: 'btn btn-small', type: 'button', 'data-testid': 'execution-list-refresh' }, 'List executions');
  const vehiclesBox = h('div', { 'data-testid': 'execution-vehicles' });
  const threshold = h('input', { type: 'number', min: 1, step: 10, value: store.driftThresholdS, 'data-testid': 'drift-threshold', 'aria-label': 'Drift alert threshold, s' }) as HTMLInputElement;
  const alertsBox = h('ol', { class: 'alerts', 'data-testid': 'alerts' });
  const alertBanner = h('div', { class: 'alert-banner', 'data-testid': 'alert-banner', hidden: true, role: 'alert' });
  const proposalText_ = h('p', { class: 'proposal-text', 'data-testid': 'proposal-text' });
  const proposalShow = h('button', { class: 'btn btn-small', type: 'button', 'data-testid': 'proposal-show', title: 'Draw the proposed plan on the map and the timeline, next to the current one' }, 'Show');
  const proposalReplan = h('button', { class: 'btn btn-small btn-primary op', type: 'button', 'data-testid': 'proposal-replan', title: 'Replan from the fleet’s state now (plans afresh, with the engine and time limit below)' }, 'Replan now');
  const proposalBox = h('div', { class: 'proposal', 'data-testid': 'proposal', hidden: true, role: 'status' }, proposalText_, h('div', { class: 'btn-row' }, proposalShow, proposalReplan));
  const discBox = h('div', { 'data-testid': 'discrepancy-table' });
  const replanEngine = engineSelect('replan-engine');
  const replanLimit = h('input', { type: 'number', class: 'op', min: 1, max: 600, value: 10, 'data-testid': 'replan-time-limit', 'aria-label': 'Replan time limit, s' }) as HTMLInputElement;
  const addContact = h('button', { class: 'btn op', type: 'button', 'data-testid': 'replan-add-contact', title: 'Draw a new contact on the map (C)' }, '+ Phase-2 contact');
  const replanList = h('div', { class: 'replan-tasks', 'data-testid': 'replan-tasks' });
  const replanBtn = h('button', { class: 'btn btn-primary op', type: 'button', 'data-testid': 'replan-button' }, 'Replan from here');
  const replanResult = h('div', { class: 'replan-result', 'data-testid': 'replan-result' });

  document.body.append(alertBanner);
  host.append(
    section(
      'execution',
      'Dispatch and watch',
      h('div', { class: 'row' }, h('label', {}, 'Time scale ×', scale), h('label', {}, 'Sea', sea), h('label', {}, 'Seed', seed)),
      dispatchBtn,
      status,
      tasksLeftLine,
      stoppingLine,
      h('div', { class: 'btn-row' }, abortBtn, followBtn, h('label', { class: 'toggle' }, trails, 'trails'), detachBtn),
      attention,
      vehiclesBox,
      actions,
      h('h3', {}, 'Alerts'),
      h('label', { class: 'inline' }, 'Alert when an action drifts more than (s)', threshold),
      alertsBox,
      proposalBox,
      h('h3', {}, 'Planned vs actual (per vehicle and action)'),
      discBox,
      h('h3', {}, 'Replan from here'),
      h('p', { class: 'muted small' }, 'Plans again from the fleet’s state now, with the tasks still to deliver plus the phase-2 contacts you draw.'),
      h('div', { class: 'row' }, h('label', {}, 'Engine', replanEngine), h('label', {}, 'Time limit, s', replanLimit)),
      addContact,
      replanList,
      replanBtn,
      replanResult,
      h('details', { class: 'watch' }, h('summary', {}, 'Watch another execution'), h('div', { class: 'row' }, watchId, watchBtn), execListBtn, execList),
    ),
  );

  dispatchBtn.addEventListener('click', () => {
    const ts = Number(scale.value);
    const sd = Number(seed.value);
    if (!(ts > 0)) return toast('The time scale must be above 0.', 'warn');
    void dispatch({ time_scale: ts, seed: Number.isFinite(sd) ? Math.trunc(sd) : 1, sea: sea.value as SeaState });
  });
  abortBtn.addEventListener('click', () => void abort());
  detachBtn.addEventListener('click', () => detach());
  followBtn.addEventListener('click', () => deps.fitVehicles());
  trails.addEventListener('change', () => deps.setTrails(trails.checked));
  watchBtn.addEventListener('click', () => {
    const id = watchId.value.trim();
    if (id) void watch(id);
  });
  execListBtn.addEventListener('click', async () => {
    clear(execList);
    try {
      const list = await api.listExecutions();
      if (!list.length) execList.append(h('li', { class: 'muted' }, 'No executions on this server.'));
      for (const x of list.slice(0, 20)) {
        const b = h('button', { class: 'btn btn-small', type: 'button', 'data-testid': `watch-${x.id}` }, 'Watch');
        b.addEventListener('click', () => void watch(x.id));
        execList.append(h('li', {}, `${x.id} · ${x.status} · plan ${x.plan_id} `, b));
      }
    } catch (err) {
      reportError(err, 'Listing executions');
    }
  });
  threshold.addEventListener('change', () => {
    const v = Number(threshold.value);
    if (v > 0) store.setDriftThreshold(v);
  });
  addContact.addEventListener('click', () => deps.drawContact());
  const doReplan = async (vehicles?: string[]) => {
    const lim = Number(replanLimit.value);
    const plan = await replanWithConfirmation({ engine: replanEngine.value || 'auto', timeLimitS: lim > 0 ? lim : 10, vehicles });
    clear(replanResult);
    if (plan)
      replanResult.append(
        h('p', { 'data-testid': 'replan-plan', 'data-plan-id': plan.id, 'data-mission-id': plan.mission_id }, `New plan ${plan.id} (${plan.status}) for new mission ${plan.mission_id}. The execution continues on it.`),
      );
  };
  replanBtn.addEventListener('click', () => void doReplan());
  proposalReplan.addEventListener('click', () => void doReplan());

  const stopOne = async (v: string) => {
    const e = store.exec;
    if (e && (await confirmDialog(`Stop ${v} (execution ${e.id})? The other vehicles go on. A replan then gives it no work unless you tick it.`, 'Stop', true))) void abort([v]);
  };
  const stopAll = async () => {
    const e = store.exec;
    if (e && (await confirmDialog(`Stop every vehicle of execution ${e.id}?`, 'Stop all', true))) void abort();
  };

  /** Who needs the operator, and what can be done: a failed part (which vehicle, why), a stopped one
   * (the data it holds), with "bring it home", "replan the others" and "stop all"; per vehicle a
   * stop while it runs its part. Rebuilt only when that changes (buttons stay put under the pointer). */
  let attentionKey = '';
  const renderAttention = () => {
    const e = store.exec;
    const running = !!e && e.status === 'running';
    const views = e ? e.vehicles : {};
    const needing = e ? Object.keys(views).sort().filter((v) => views[v].status === 'failed' || (e.stopped.includes(v) && views[v].status !== 'active')) : [];
    const key = JSON.stringify([e?.id, e?.status, Object.entries(views).map(([v, x]) => [v, x.status]), e?.stopped, e?.failures, e?.held, e?.tasksLeft, store.readOnly]);
    if (key === attentionKey) return syncAttention();
    attentionKey = key;
    clear(attention);
    clear(actions);
    if (!e) {
      attention.hidden = true;
      return;
    }
    const button = (label: string, testid: string, on: () => void, cls = 'btn btn-small op') => {
      const b = h('button', { class: cls, type: 'button', 'data-testid': testid }, label);
      b.addEventListener('click', on);
      return b;
    };
    if (running) {
      for (const v of Object.keys(views).sort()) {
        if (views[v].status === 'active' && !e.stopped.includes(v)) actions.append(button(`Stop ${v}`, `vehicle-stop-${v}`, () => void stopOne(v), 'btn btn-small btn-danger op'));
      }
    }
    attention.hidden = !needing.length || (!running && !e.tasksLeft.length);
    if (attention.hidden) return;
    attention.className = `attention${needing.some((v) => views[v].status === 'failed') ? '' : ' stopped-only'}`;
    for (const v of needing) {
      const failed = views[v].status === 'failed';
      const held = e.held[v] ?? [];
      const words = failed ? `${v} failed its part: ${e.failures[v] ?? 'see the alerts'}` : `${v} was stopped by the operator`;
      const home = button(`Bring ${v} home`, `vehicle-home-${v}`, async () => {
        if (await confirmDialog(`Send ${v} its own plan to its depot${held.length ? `, delivering ${held.join(', ')} there` : ''}? The other vehicles go on with their parts.`, 'Bring it home')) {
          if (await bringHome(v)) toast(`${v} is on its way home.`, 'ok');
        }
      });
      if (views[v].status === 'battery_empty') home.dataset.blocked = '1';
      attention.append(h('div', { 'data-testid': `attention-${v}` },
        h('p', {}, h('b', {}, failed ? '⚠ ' : '■ '), words, held.length ? ` · holds ${held.join(', ')} (not delivered)` : ''),
        h('div', { class: 'btn-row' }, home)));
    }
    attention.append(h('div', { class: 'btn-row' },
      button('Replan the others', 'attention-replan', () => void doReplan(), 'btn btn-small btn-primary op'),
      running ? button('Stop all', 'attention-stop-all', () => void stopAll(), 'btn btn-small btn-danger op') : null));
    syncAttention();
  };
  /** The buttons above on or off (read-only, the server not answering) without rebuilding them. */
  const syncAttention = () => {
    const usable = !store.readOnly && !store.serverDown;
    for (const b of [...attention.querySelectorAll('button'), ...actions.querySelectorAll('button')]) {
      b.disabled = !usable || b.dataset.blocked === '1';
      b.title = usable ? '' : store.serverDown ? 'the server does not answer' : 'read-only: log in with the operator token';
    }
  };
  proposalShow.addEventListener('click', async () => {
    const p = store.exec?.proposal;
    if (!p) return;
    if (store.comparePlan?.id === p.plan_id) hideProposal();
    else {
      proposalShow.disabled = true;
      try {
        await showProposal();
      } finally {
        proposalShow.disabled = false;
      }
    }
    renderProposal();
  });

  let bannerTimer = 0;
  store.events.on('alert', (a) => {
    alertBanner.hidden = false;
    alertBanner.textContent = `⚠ ${a.message}${a.delay_s != null ? ` (predicted delay ${Math.round(a.delay_s)} s)` : ''}`;
    window.clearTimeout(bannerTimer);
    bannerTimer = window.setTimeout(() => (alertBanner.hidden = true), 12000);
  });
  alertBanner.addEventListener('click', () => (alertBanner.hidden = true));

  const renderReplan = () => {
    clear(replanList);
    const e = store.exec;
    if (!e) return;
    const { remaining, added, delivered } = replanTasks();
    replanList.append(
      h('p', { 'data-testid': 'replan-summary' }, `${remaining.length} task(s) still to deliver, ${added.length} new, ${delivered.length} delivered.`),
      ...(added.length ? [h('ul', { 'data-testid': 'replan-new-tasks' }, added.map((t) => h('li', {}, `${t.id} (${t.type === 'sample' ? 'contact' : 'area'}, ${t.payload})`)))] : []),
    );
  };

  let lastStatusRender = 0;
  const renderStatus = (force = false) => {
    const e = store.exec;
    const now = performance.now();
    if (!force && now - lastStatusRender < 250) return;
    lastStatusRender = now;
    if (!e) {
      status.textContent = 'Not executing.';
      status.dataset.status = 'idle';
      status.className = 'exec-status';
      tasksLeftLine.hidden = stoppingLine.hidden = true;
      clear(vehiclesBox);
      renderAttention();
      return;
    }
    status.dataset.status = e.status;
    status.dataset.executionId = e.id;
    status.className = `exec-status exec-${e.status}`;
    status.textContent = `${e.status.toUpperCase()} · sim ${fmtClock(e.simTime)} · execution ${e.id} · plan ${e.planId}${e.status === 'running' && !e.connected ? ' · reconnecting…' : ''}`;
    tasksLeftLine.hidden = e.status === 'running' || !e.tasksLeft.length;
    tasksLeftLine.textContent = `Tasks not delivered: ${e.tasksLeft.join(', ')}`;
    const waiting = Object.entries(e.stopping);
    stoppingLine.hidden = !waiting.length;
    stoppingLine.textContent = waiting.map(([v, w]) => `${v}: ${w}`).join(' · ');
    renderAttention();
    clear(vehiclesBox);
    const rows = Object.entries(e.vehicles);
    if (rows.length)
      vehiclesBox.append(
        h(
          'table',
          { class: 'grid' },
          h('thead', {}, h('tr', {}, h('th', {}, 'vehicle'), h('th', {}, 'doing'), h('th', {}, 'battery'), h('th', {}, 'depth'))),
          h(
            'tbody',
            {},
            rows.map(([id, v]) => h('tr', { 'data-testid': `execution-vehicle-${id}` }, h('td', {}, id), h('td', {}, `${v.action ?? 'idle'}${v.task ? ` ${v.task}` : ''}`), h('td', { class: 'num' }, v.battery_wh != null ? `${fmtNum(v.battery_wh, 1)} Wh` : '—'), h('td', { class: 'num' }, v.depth_m != null ? `${fmtNum(v.depth_m, 1)} m` : '—'))),
          ),
        ),
      );
  };

  const renderAlerts = () => {
    clear(alertsBox);
    const e = store.exec;
    if (!e || !e.alerts.length) {
      alertsBox.append(h('li', { class: 'muted' }, 'No alerts.'));
      return;
    }
    for (const a of e.alerts.slice(0, 30)) alertsBox.append(h('li', { class: `alert alert-${a.source}`, 'data-testid': 'alert-item' }, h('b', {}, fmtClock(a.at_s)), ` ${a.message}`, a.delay_s != null && a.source === 'server' ? ` (predicted delay ${Math.round(a.delay_s)} s)` : ''));
  };

  /** The latest replan proposal, while it still applies (no replan since it was made). */
  const renderProposal = () => {
    const e = store.exec;
    const p = e?.proposal ?? null;
    if (!e || !p || proposalStale(p, e.planStart, e.planId)) {
      if (p && store.comparePlan?.id === p.plan_id && e && proposalStale(p, e.planStart, e.planId)) hideProposal();
      proposalBox.hidden = true;
      return;
    }
    proposalBox.hidden = false;
    proposalBox.dataset.planId = p.plan_id;
    proposalBox.dataset.missionId = p.mission_id;
    proposalBox.dataset.atS = String(p.at_s);
    const better = p.gain_s !== null && p.gain_s > 0;
    proposalBox.className = `proposal${better ? ' better' : ''}`;
    proposalText_.textContent = proposalText(p) + (e.status === 'running' ? '' : ' · the execution has ended');
    proposalText_.title = `${p.message} · plan ${p.plan_id} of mission ${p.mission_id}, planned from ${fmtClock(p.at_s)} (makespan ${Math.round(p.makespan_s)} s)`;
    const shown = store.comparePlan?.id === p.plan_id;
    proposalShow.textContent = shown ? 'Hide' : 'Show';
    proposalShow.dataset.shown = String(shown);
  };

  const renderDiscrepancy = () => {
    clear(discBox);
    const e = store.exec;
    if (!e || !e.discrepancy.length) {
      discBox.append(h('p', { class: 'muted' }, e ? 'No finished actions yet.' : 'Dispatch a plan to compare planned and actual durations.'));
      return;
    }
    discBox.append(
      h(
        'table',
        { class: 'grid' },
        h('thead', {}, h('tr', {}, h('th', {}, 'vehicle'), h('th', {}, 'action'), h('th', {}, 'count'), h('th', { title: 'mean of actual minus planned duration' }, 'mean, s'), h('th', {}, 'std, s'))),
        h(
          'tbody',
          {},
          e.discrepancy.map((r) => h('tr', { 'data-testid': `discrepancy-${r.vehicle}-${r.action}` }, h('td', {}, r.vehicle), h('td', {}, r.action), h('td', { class: 'num' }, String(r.count)), h('td', { class: `num${Math.abs(r.mean_s) > store.driftThresholdS ? ' bad' : ''}` }, fmtNum(r.mean_s, 1)), h('td', { class: 'num' }, fmtNum(r.std_s, 1)))),
        ),
      ),
    );
  };

  const syncControls = () => {
    setOperatorControls(host, !store.readOnly);
    const e = store.exec;
    const running = !!e && e.status === 'running';
    // what needs the server is off while it does not answer (the badge says so)
    const down = store.serverDown;
    dispatchBtn.disabled = store.readOnly || down || !store.plan || store.plan.status !== 'solved' || running;
    abortBtn.disabled = store.readOnly || down || !running;
    replanBtn.disabled = store.readOnly || down || !e;
    proposalReplan.disabled = store.readOnly || down || !e;
    if (down) for (const b of [dispatchBtn, abortBtn, replanBtn]) b.title = 'the server does not answer';
    syncAttention();
    addContact.disabled = store.readOnly || !e;
    detachBtn.disabled = !e;
  };

  store.events.on('exec', () => {
    renderStatus(true);
    renderAlerts();
    renderDiscrepancy();
    renderReplan();
    renderProposal();
    syncControls();
  });
  store.events.on('proposal', ({ exec, proposal }) => {
    if (exec !== store.exec) return;
    renderProposal();
    if (proposal && !proposalBox.hidden) toast(proposalText(proposal), 'info', 6000);
  });
  store.events.on('compare', () => renderProposal());
  store.events.on('execTick', () => renderStatus());
  store.events.on('execEvent', () => renderReplan());
  store.events.on('mission', () => renderReplan());
  store.events.on('plan', syncControls);
  store.events.on('role', syncControls);
  store.events.on('server', () => {
    syncControls();
    renderAttention();
  });
  store.events.on('busy', (b) => {
    if (b.what === 'replan') replanBtn.textContent = b.on ? 'Replanning…' : 'Replan from here';
    if (b.what === 'replan') proposalReplan.textContent = b.on ? 'Replanning…' : 'Replan now';
    if (b.what === 'replan') {
      const lb = attention.querySelector<HTMLButtonElement>('[data-testid=attention-replan]');
      if (lb) lb.textContent = b.on ? 'Replanning…' : 'Replan the others';
    }
    if (b.what === 'replan' && b.on) {
      replanBtn.disabled = true;
      proposalReplan.disabled = true;
    } else syncControls();
  });
  renderStatus(true);
  renderAlerts();
  renderDiscrepancy();
  renderProposal();
  syncControls();
}
