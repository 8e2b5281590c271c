// Diagnosis view: when planning found no plan, say why in plain words, list the infeasible
// tasks (also highlighted on the map), and offer each relaxation as a one-click fix.
import type { DiagnosisIssue, Relaxation } from '../api/models';
import { fmtEnergy } from '../lib/format';
import { applyRelaxation } from '../planning';
import { store } from '../state';
import { clear, h, section, setOperatorControls } from '../ui';

const ISSUE_WORDS: Record<string, string> = {
  no_vehicle_with_payload: 'No vehicle carries the payload',
  not_enough_energy: 'Not enough energy',
  vehicle_unavailable: 'Vehicle unavailable',
  shared_start: 'Vehicles share a start location',
  too_large_for_engine: 'Too large for the engine',
  jointly_infeasible: 'Possible one by one, not all together',
  engine_failure: 'The engine failed',
  no_plan_found: 'No plan found in the time limit',
  in_keep_out: 'Inside a keep-out area',
  too_shallow: 'Water too shallow',
  no_workable_water: 'Nothing left to work in',
  unreachable: 'Cannot be reached by water',
};

const RELAX_VERB: Record<string, (r: Relaxation) => string> = {
  drop_task: (r) => `Drop task ${r.task}`,
  change_payload: (r) => `Use ${r.payload} for ${r.task}`,
  raise_battery: (r) => `Charge ${r.vehicle} to ${r.battery_wh != null ? Math.ceil(r.battery_wh) : '?'} Wh`,
  enable_vehicle: (r) => `Make ${r.vehicle} available`,
  add_payload: (r) => `Fit ${r.payload} on ${r.vehicle}`,
  lower_min_depth: (r) => `Let ${r.vehicle} work in ${r.min_depth_m != null ? r.min_depth_m : '?'} m of water`,
  move_point: (r) => `Move ${r.task ?? r.vehicle ?? 'it'} out of the area`,
  other_vehicle: (r) => `Another vehicle for ${r.task ?? '?'}`,
};

function issueText(i: DiagnosisIssue): string {
  const head = ISSUE_WORDS[i.kind] ?? i.kind.replace(/_/g, ' ');
  const who = [i.task ? `task ${i.task}` : '', i.vehicle ? `vehicle ${i.vehicle}` : ''].filter(Boolean).join(', ');
  const energy = i.need_wh != null ? ` (needs ${fmtEnergy(i.need_wh)}${i.have_wh != null ? `, has ${fmtEnergy(i.have_wh)}` : ''})` : '';
  return `${head}${who ? ` — ${who}` : ''}${energy}: ${i.message}`;
}

export function initDiagnosisPanel(host: HTMLElement, deps: { engine: () => string; timeLimit: () => number; zoomTo: (task: string) => void }): void {
  const body = h('div', { class: 'diagnosis', 'data-testid': 'diagnosis', hidden: true });
  const sec = section('diagnosis', 'Why there is no plan', body);
  sec.hidden = true;
  host.append(sec);

  const render = () => {
    const p = store.plan;
    clear(body);
    const d = p && p.status !== 'solved' ? p.diagnosis : null;
    sec.hidden = !p || p.status === 'solved';
    body.hidden = sec.hidden;
    if (!p || p.status === 'solved') return;
    body.dataset.status = p.status;
    body.append(h('p', { class: 'diag-summary', 'data-testid': 'diagnosis-summary' }, d?.summary ?? p.message ?? `The planner answered "${p.status}" without a diagnosis.`));
    if (d?.issues.length) {
      body.append(h('h3', {}, 'Problems'), h('ul', { class: 'diag-issues', 'data-testid': 'diagnosis-issues' }, d.issues.map((i, k) => h('li', { 'data-testid': `diagnosis-issue-${k}`, 'data-kind': i.kind }, issueText(i)))));
    }
    if (d?.infeasible_tasks.length) {
      body.append(
        h('h3', {}, 'Tasks that cannot be done'),
        h(
          'ul',
          { class: 'diag-tasks', 'data-testid': 'infeasible-tasks' },
          d.infeasible_tasks.map((t) => {
            const b = h('button', { class: 'btn btn-small btn-bad', type: 'button', 'data-testid': `infeasible-task-${t}` }, t);
            b.addEventListener('click', () => {
              store.select(t);
              deps.zoomTo(t);
            });
            return h('li', {}, b);
          }),
        ),
      );
    }
    if (d?.relaxations.length) {
      body.append(
        h('h3', {}, 'One click to fix (edits the mission, saves it and plans again)'),
        h(
          'div',
          { class: 'relaxations' },
          d.relaxations.map((r, k) => {
            const label = (RELAX_VERB[r.kind] ?? (() => r.kind))(r);
            const b = h(
              'button',
              { class: 'btn btn-relax op', type: 'button', 'data-testid': `relaxation-${k}`, 'data-kind': r.kind, title: r.message },
              h('b', {}, label),
              r.verified ? h('span', { class: 'verified', title: 'the relaxed mission was planned and solved' }, ' ✔ verified') : null,
              h('span', { class: 'relax-msg' }, r.message),
            );
            b.addEventListener('click', () => void applyRelaxation(r, { engine: deps.engine(), timeLimitS: deps.timeLimit() }));
            return b;
          }),
        ),
      );
    } else if (d) {
      body.append(h('p', { class: 'muted' }, 'No automatic fix is known: change the mission (payloads, batteries, tasks) and plan again.'));
    }
    setOperatorControls(body, !store.readOnly && !store.planning);
  };
  store.events.on('plan', (p) => {
    render();
    if (p && p.status !== 'solved') window.setTimeout(() => sec.scrollIntoView({ block: 'start', behavior: 'smooth' }), 50);
  });
  store.events.on('role', render);
  store.events.on('busy', render);
  render();
}
