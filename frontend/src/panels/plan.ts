// Plan panel: engine and time limit, the Plan button with the solver's progress, the mission's
// plans (show one, compare a second), the shown plan's verdict, bounds, figures and downloads.
import type { PlanSummary } from '../api/models';
import { vehicleColor } from '../lib/colors';
import { escapeHtml, fmtClock, fmtDistance, fmtDuration, fmtEnergy } from '../lib/format';
import { downloadPddl, imcLink } from '../importexport';
import { cancelPlanning, lowerBoundGap, planEvents, refreshPlans, runPlan, showPlan, vehicleFigures } from '../planning';
import type { PlanProgress } from '../lib/progress';
import { store } from '../state';
import { api } from '../api/client';
import { clear, h, reportError, section, setOperatorControls } from '../ui';
import { engineSelect } from './engines';

export interface PlanControls {
  plan: () => void;
  engine: () => string;
  timeLimit: () => number;
}

function pct(x: number | null): string {
  return x === null ? '—' : `${(x * 100).toFixed(1)} %`;
}

function sparkline(points: PlanProgress[]): SVGSVGElement {
  const ns = 'http://www.w3.org/2000/svg';
  const svg = document.createElementNS(ns, 'svg');
  svg.setAttribute('viewBox', '0 0 300 70');
  svg.setAttribute('class', 'sparkline');
  svg.setAttribute('data-testid', 'plan-progress-chart');
  if (points.length) {
    const t1 = Math.max(...points.map((p) => p.t_s), 0.001);
    const lo = Math.min(...points.map((p) => p.makespan_s));
    const hi = Math.max(...points.map((p) => p.makespan_s));
    const y = (m: number) => (hi === lo ? 35 : 8 + ((m - lo) / (hi - lo)) * 54);
    const x = (t: number) => 6 + (t / t1) * 288;
    let d = '';
    points.forEach((p, i) => {
      d += `${i ? 'H' : 'M'}${x(p.t_s).toFixed(1)} ${i ? '' : y(p.makespan_s).toFixed(1)}`;
      if (i) d += `V${y(p.makespan_s).toFixed(1)}`;
    });
    d = d.replace(/H([\d.]+) V/g, 'H$1V');
    const path = document.createElementNS(ns, 'path');
    path.setAttribute('d', d);
    path.setAttribute('fill', 'none');
    path.setAttribute('stroke', '#0b57d0');
    path.setAttribute('stroke-width', '3');
    svg.append(path);
    const last = points[points.length - 1];
    const dot = document.createElementNS(ns, 'circle');
    dot.setAttribute('cx', x(last.t_s).toFixed(1));
    dot.setAttribute('cy', y(last.makespan_s).toFixed(1));
    dot.setAttribute('r', '5');
    dot.setAttribute('fill', '#0b57d0');
    svg.append(dot);
  }
  return svg;
}

export function initPlanPanel(host: HTMLElement): PlanControls {
  const engine = engineSelect('engine-select');
  const limit = h('input', { type: 'number', class: 'op', min: 1, max: 600, step: 1, value: 10, 'data-testid': 'time-limit', 'aria-label': 'Time limit, s' }) as HTMLInputElement;
  const planBtn = h('button', { class: 'btn btn-primary btn-big op', type: 'button', 'data-testid': 'plan-button', title: 'Plan (P)' }, 'Plan');
  const cancelBtn = h('button', { class: 'btn btn-danger', type: 'button', 'data-testid': 'plan-cancel', hidden: true }, 'Stop the solver (keep the best plan)');
  cancelBtn.addEventListener('click', () => void cancelPlanning());
  const status = h('div', { class: 'plan-status status-idle', 'data-testid': 'plan-status', 'data-status': 'idle', role: 'status' }, 'No plan yet.');
  const staleText = h('span', { 'data-testid': 'plan-stale-text' });
  const replan = h('button', { class: 'btn btn-small op', type: 'button', 'data-testid': 'plan-stale-replan' }, 'Plan again');
  const stale = h('div', { class: 'plan-stale warning', 'data-testid': 'plan-stale', hidden: true, role: 'status' }, staleText, replan);
  const progressBox = h('div', { class: 'plan-progress', 'data-testid': 'plan-progress', hidden: true });
  const plansTable = h('div', { class: 'plans-table-wrap', 'data-testid': 'plans-table' });
  const refreshBtn = h('button', { class: 'btn btn-small', type: 'button', 'data-testid': 'plans-refresh' }, 'Refresh');
  const summary = h('div', { class: 'plan-summary', 'data-testid': 'plan-summary' });
  const figures = h('div', { class: 'vehicle-figures', 'data-testid': 'vehicle-figures' });
  const compare = h('div', { class: 'plan-compare', 'data-testid': 'plan-compare' });
  const downloads = h('div', { class: 'plan-downloads', 'data-testid': 'plan-downloads' });
  const robust = h('div', { class: 'robustness', 'data-testid': 'plan-robustness' });

  host.append(
    section(
      'plan',
      'Plan',
      h('div', { class: 'row' }, h('label', {}, 'Engine', engine), h('label', {}, 'Time limit, s', limit)),
      planBtn,
      cancelBtn,
      status,
      stale,
      progressBox,
      h('h3', {}, 'Plans of this mission ', refreshBtn),
      plansTable,
      summary,
      figures,
      compare,
      robust,
      downloads,
    ),
  );

  const controls: PlanControls = {
    engine: () => engine.value || 'auto',
    timeLimit: () => {
      const v = Number(limit.value);
      return Number.isFinite(v) && v > 0 ? v : 10;
    },
    plan: () => void runPlan({ engine: controls.engine(), timeLimitS: controls.timeLimit() }),
  };
  planBtn.addEventListener('click', controls.plan);
  replan.addEventListener('click', controls.plan);
  // the shown plan was made for the mission as it was: a task, a vehicle, a keep-out area or the
  // depth changed since, and the routes may cross what is closed now
  const renderStale = () => {
    stale.hidden = !store.planStale;
    if (!store.planStale) return;
    const what = store.planChanges();
    staleText.textContent = `⚠ This plan is out of date: ${what.length ? what.join('; ') : 'the mission changed'} since it was made. Plan again.`;
  };
  store.events.on('planStale', renderStale);
  store.events.on('mission', renderStale);
  store.events.on('plan', renderStale);
  refreshBtn.addEventListener('click', () => void refreshPlans());

  planEvents.on('status', (s) => {
    status.textContent = s.text;
    status.className = `plan-status status-${s.kind}`;
    status.dataset.status = s.kind === 'busy' ? 'planning' : s.kind === 'ok' ? 'solved' : s.kind === 'bad' ? store.plan?.status ?? 'failed' : 'idle';
  });
  let lastPts: PlanProgress[] = [];
  store.events.on('busy', (b) => {
    if (b.what === 'plan' && !b.on && !lastPts.length) progressBox.hidden = true;
  });
  planEvents.on('progress', (pts) => {
    lastPts = pts;
    clear(progressBox);
    progressBox.hidden = !pts.length && !store.planning;
    if (!pts.length) {
      if (store.planning) progressBox.append(h('p', { class: 'muted' }, 'Waiting for the first plan…'));
      return;
    }
    const last = pts[pts.length - 1];
    progressBox.append(
      h('div', { class: 'progress-head' }, h('b', { 'data-testid': 'plan-progress-best' }, `best ${fmtDuration(last.makespan_s)}`), ` after ${last.t_s.toFixed(1)} s · ${pts.length} improvement(s)`),
      sparkline(pts),
      h('ol', { class: 'progress-list', 'data-testid': 'plan-progress-list' }, pts.slice(-6).map((p) => h('li', {}, `${p.t_s.toFixed(1)} s: ${Math.round(p.makespan_s)} s (${p.engine})`))),
    );
  });

  const renderPlans = (plans: PlanSummary[]) => {
    clear(plansTable);
    if (!plans.length) {
      plansTable.append(h('p', { class: 'muted' }, store.missionId ? 'No plans for this mission yet.' : 'Save the mission, then plan it.'));
      return;
    }
    const rows = plans.map((p) => {
      const shown = store.plan?.id === p.id;
      const cmp = store.comparePlan?.id === p.id;
      const solving = (p.status as string) === 'solving';
      const show = h('input', { type: 'radio', name: 'plan-show', checked: shown, disabled: solving, 'data-testid': `plan-show-${p.id}`, 'aria-label': `Show ${p.id}` }) as HTMLInputElement;
      show.addEventListener('change', () => void showPlan(p.id));
      const cb = h('input', { type: 'checkbox', checked: cmp, disabled: shown || solving, 'data-testid': `plan-compare-${p.id}`, 'aria-label': `Compare ${p.id}` }) as HTMLInputElement;
      cb.addEventListener('change', () => {
        if (cb.checked) void showPlan(p.id, { compare: true });
        else store.setCompare(null);
      });
      const gap = lowerBoundGap(p);
      return h(
        'tr',
        { class: `${shown ? 'shown' : ''}${cmp ? ' compared' : ''}`, 'data-testid': `plan-row-${p.id}`, title: `${p.id}${p.created_at ? ` · made ${String(p.created_at).replace('T', ' ').slice(0, 19)}` : ''}` },
        h('td', {}, show),
        h('td', {}, cb),
        h('td', {}, p.engine),
        h('td', { class: `st st-${p.status}` }, p.status),
        h('td', { class: 'num' }, p.makespan_s != null ? fmtClock(p.makespan_s) : '—'),
        h('td', { class: 'num' }, pct(gap)),
      );
    });
    plansTable.append(
      h(
        'table',
        { class: 'grid' },
        h('thead', {}, h('tr', {}, h('th', { title: 'show' }, 'show'), h('th', { title: 'compare' }, 'cmp'), h('th', {}, 'engine'), h('th', {}, 'status'), h('th', {}, 'makespan'), h('th', { title: 'gap to the proven lower bound' }, 'LB gap'))),
        h('tbody', {}, rows),
      ),
    );
  };

  const renderPlan = () => {
    const p = store.plan;
    clear(summary);
    clear(figures);
    clear(downloads);
    if (!p) return;
    if (!store.planning) {
      const ok = p.status === 'solved';
      status.textContent = ok ? `Plan ${p.id}: solved by ${p.engine}, makespan ${fmtDuration(p.makespan_s)}.` : `Plan ${p.id}: ${p.status}. ${p.diagnosis?.summary ?? p.message ?? ''}`;
      status.className = `plan-status status-${ok ? 'ok' : 'bad'}`;
      status.dataset.status = p.status;
    }
    const gap = lowerBoundGap(p);
    const check = p.check
      ? h(
          'div',
          { class: `check ${p.check.valid ? 'check-ok' : 'check-bad'}`, 'data-testid': 'plan-check', 'data-valid': String(p.check.valid) },
          p.check.valid ? '✔ rule checker: the plan obeys every rule' : `✖ rule checker: ${p.check.problems.length} problem(s)`,
          p.check.problems.length ? h('ul', {}, p.check.problems.slice(0, 12).map((x) => h('li', {}, x))) : null,
        )
      : h('div', { class: 'check muted', 'data-testid': 'plan-check', 'data-valid': 'unknown' }, 'rule checker: no verdict in this plan');
    summary.append(
      h(
        'dl',
        { class: 'facts' },
        h('dt', {}, 'plan'),
        h('dd', { 'data-testid': 'plan-id' }, p.id),
        h('dt', {}, 'mission'),
        h('dd', { 'data-testid': 'plan-mission-id' }, p.mission_id),
        h('dt', {}, 'engine'),
        h('dd', {}, p.engine),
        h('dt', {}, 'status'),
        h('dd', { class: `st st-${p.status}` }, p.status),
        h('dt', {}, 'makespan'),
        h('dd', { 'data-testid': 'plan-makespan' }, fmtDuration(p.makespan_s)),
        h('dt', {}, 'lower bound'),
        h('dd', { 'data-testid': 'plan-lower-bound' }, p.lower_bound_s != null ? `${fmtDuration(p.lower_bound_s)} (gap ${pct(gap)})` : '—'),
        h('dt', {}, 'solve time'),
        h('dd', {}, `${p.solve_time_s.toFixed(1)} s${p.first_plan_s != null ? ` (first plan after ${p.first_plan_s.toFixed(1)} s)` : ''}`),
      ),
      check,
      ...(p.message ? [h('p', { class: 'muted', 'data-testid': 'plan-message' }, p.message)] : []),
    );

    if (p.status === 'solved') {
      const rows = vehicleFigures(p, store.planMission);
      const order = (store.planMission ?? store.mission).vehicles.map((v) => v.id);
      figures.append(
        h('h3', {}, 'Per vehicle'),
        h(
          'table',
          { class: 'grid' },
          h('thead', {}, h('tr', {}, h('th', {}, 'vehicle'), h('th', {}, 'time'), h('th', {}, 'distance'), h('th', {}, 'energy'), h('th', {}, 'battery left'))),
          h(
            'tbody',
            {},
            rows.map((r) =>
              h(
                'tr',
                { 'data-testid': `vehicle-figures-${r.vehicle}` },
                h('td', {}, h('span', { class: 'swatch', style: `background:${vehicleColor(r.vehicle, order)}` }), r.vehicle),
                h('td', { class: 'num' }, fmtDuration(r.end_s)),
                h('td', { class: 'num' }, fmtDistance(r.distance_m)),
                h('td', { class: 'num' }, fmtEnergy(r.energy_wh)),
                h('td', { class: `num${r.battery_left_wh !== null && r.battery_left_wh < 0 ? ' bad' : ''}` }, r.battery_left_wh === null ? '—' : `${fmtEnergy(r.battery_left_wh)}${r.battery_wh ? ` (${Math.round((r.battery_left_wh / r.battery_wh) * 100)} %)` : ''}`),
              ),
            ),
          ),
        ),
      );
      const mk = (which: 'domain' | 'problem' | 'plan', label: string) => {
        const b = h('button', { class: 'btn btn-small', type: 'button', 'data-testid': `download-pddl-${which}` }, label);
        b.addEventListener('click', () => void downloadPddl(p, which));
        return b;
      };
      downloads.append(
        h('h3', {}, 'Downloads'),
        h('div', { class: 'btn-row' }, mk('domain', 'PDDL domain'), mk('problem', 'PDDL problem'), mk('plan', 'PDDL plan')),
        h('div', { class: 'btn-row' }, rows.map((r) => imcLink(p, r.vehicle))),
      );
    } else {
      const mk = (which: 'domain' | 'problem', label: string) => {
        const b = h('button', { class: 'btn btn-small', type: 'button', 'data-testid': `download-pddl-${which}` }, label);
        b.addEventListener('click', () => void downloadPddl(p, which));
        return b;
      };
      downloads.append(h('h3', {}, 'Downloads'), h('div', { class: 'btn-row' }, mk('domain', 'PDDL domain'), mk('problem', 'PDDL problem')));
    }
  };

  const renderRobust = () => {
    clear(robust);
    const p = store.plan;
    if (!p || p.status !== 'solved') return;
    const runs = h('input', { type: 'number', min: 1, max: 500, value: 30, 'data-testid': 'robustness-runs', 'aria-label': 'Runs' }) as HTMLInputElement;
    const sea = h('select', { 'data-testid': 'robustness-sea', 'aria-label': 'Sea state' }, h('option', { value: 'calm' }, 'calm'), h('option', { value: 'realistic' }, 'realistic'), h('option', { value: 'rough' }, 'rough')) as HTMLSelectElement;
    sea.value = 'realistic';
    const out = h('div', { 'data-testid': 'robustness-result' });
    const go = h('button', { class: 'btn btn-small', type: 'button', 'data-testid': 'robustness-button' }, 'Simulate');
    go.addEventListener('click', async () => {
      go.setAttribute('disabled', '');
      clear(out);
      out.append(h('p', { class: 'muted' }, 'Simulating…'));
      try {
        const r = await api.evaluate(p.id, Math.max(1, Math.min(500, Number(runs.value) || 30)), sea.value, 1);
        clear(out);
        out.append(
          h(
            'dl',
            { class: 'facts' },
            h('dt', {}, 'planned'),
            h('dd', {}, fmtDuration(r.planned_makespan_s)),
            h('dt', {}, 'median'),
            h('dd', {}, fmtDuration(r.p50_makespan_s)),
            h('dt', {}, '90 % within'),
            h('dd', {}, fmtDuration(r.p90_makespan_s)),
            h('dt', {}, 'all data home'),
            h('dd', {}, `${Math.round(r.p_all_delivered * 100)} % of ${r.runs} runs`),
            h('dt', {}, `by ${fmtDuration(r.deadline_s)}`),
            h('dd', {}, `${Math.round(r.p_all_delivered_before_deadline * 100)} %`),
          ),
        );
      } catch (e) {
        clear(out);
        reportError(e, 'Simulating the plan');
      } finally {
        go.removeAttribute('disabled');
      }
    });
    robust.append(h('details', {}, h('summary', {}, 'Robustness (Monte-Carlo in the simulated sea)'), h('div', { class: 'row' }, h('label', {}, 'Runs', runs), h('label', {}, 'Sea', sea), go), out));
  };

  const renderCompare = () => {
    clear(compare);
    const a = store.plan;
    const b = store.comparePlan;
    if (!a || !b) return;
    const fa = vehicleFigures(a, store.planMission);
    const fb = vehicleFigures(b, store.planMission);
    const total = (rows: typeof fa, k: 'distance_m' | 'energy_wh') => rows.reduce((s, r) => s + r[k], 0);
    const line = (label: string, x: string, y: string, better?: number) =>
      h('tr', {}, h('th', {}, label), h('td', { class: `num${better === -1 ? ' better' : ''}` }, x), h('td', { class: `num${better === 1 ? ' better' : ''}` }, y));
    const cmpNum = (x: number | null, y: number | null) => (x == null || y == null || x === y ? 0 : x < y ? -1 : 1);
    const vehicles = [...new Set([...fa.map((r) => r.vehicle), ...fb.map((r) => r.vehicle)])];
    compare.append(
      h('h3', {}, 'Comparison'),
      h(
        'table',
        { class: 'grid compare' },
        h('thead', {}, h('tr', {}, h('th', {}, ''), h('th', {}, `shown (${escapeHtml(a.engine)})`), h('th', {}, `compared (${escapeHtml(b.engine)})`))),
        h(
          'tbody',
          {},
          line('plan', a.id, b.id),
          line('status', a.status, b.status),
          line('makespan', fmtDuration(a.makespan_s), fmtDuration(b.makespan_s), cmpNum(a.makespan_s ?? null, b.makespan_s ?? null)),
          line('LB gap', pct(lowerBoundGap(a)), pct(lowerBoundGap(b))),
          line('solve time', `${a.solve_time_s.toFixed(1)} s`, `${b.solve_time_s.toFixed(1)} s`, cmpNum(a.solve_time_s, b.solve_time_s)),
          line('check', a.check ? (a.check.valid ? 'valid' : 'INVALID') : '—', b.check ? (b.check.valid ? 'valid' : 'INVALID') : '—'),
          line('distance', fmtDistance(total(fa, 'distance_m')), fmtDistance(total(fb, 'distance_m')), cmpNum(total(fa, 'distance_m'), total(fb, 'distance_m'))),
          line('energy', fmtEnergy(total(fa, 'energy_wh')), fmtEnergy(total(fb, 'energy_wh')), cmpNum(total(fa, 'energy_wh'), total(fb, 'energy_wh'))),
          vehicles.map((v) => {
            const x = fa.find((r) => r.vehicle === v);
            const y = fb.find((r) => r.vehicle === v);
            return line(`${v} time`, x ? fmtDuration(x.end_s) : '—', y ? fmtDuration(y.end_s) : '—');
          }),
        ),
      ),
    );
  };

  store.events.on('plans', renderPlans);
  store.events.on('plan', () => {
    renderPlan();
    renderRobust();
    renderPlans(store.plans);
    renderCompare();
  });
  store.events.on('compare', () => {
    renderPlans(store.plans);
    renderCompare();
  });
  store.events.on('saved', (id) => void refreshPlans(id));
  const syncControls = () => {
    setOperatorControls(host, !store.readOnly);
    planBtn.disabled = store.readOnly || store.planning;
    planBtn.textContent = store.planning ? 'Planning…' : 'Plan';
    cancelBtn.hidden = !store.planning;
  };
  store.events.on('role', syncControls);
  store.events.on('busy', syncControls);
  syncControls();
  renderPlans([]);
  return controls;
}

