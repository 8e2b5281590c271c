// The replan's confirmation: the server plans (POST .../replan/preview) and the operator sees, per
// vehicle, whether it takes work and what it gets (the tasks it collects, the data on board it
// carries home), and the data left on board vehicles that take no work ("bring it home"). A stopped
// or failed vehicle is unticked unless the operator ticks it; changing the ticks plans again. Only
// "Switch to this plan" switches (POST .../switch, which the server refuses when the fleet moved on
// since: said here, with "Plan again"). Cancel drops the proposal (the simulated fleet, waiting for
// it, goes on).
import { ApiError } from '../api/client';
import type { PlanDocument, ReplanAssignment, ReplanPreview } from '../api/models';
import { adoptPlan, bringHome, dismissProposal, previewReplan } from '../execution';
import { fmtClock } from '../lib/format';
import { store } from '../state';
import { clear, h, toast } from '../ui';

export interface ReplanAsk {
  engine: string;
  timeLimitS: number;
  /** who takes work (default: the server's: not the stopped or failed vehicles) */
  vehicles?: string[];
}

function statusWords(v: string, status: string | null | undefined): string {
  const e = store.exec;
  if (status === 'failed') return 'its part failed';
  if (status === 'battery_empty') return 'battery empty';
  if (e && e.stopped.includes(v)) return status === 'active' ? 'on its way home' : 'stopped';
  return status ?? 'idle';
}

function gets(a: ReplanAssignment): string {
  if (!a.takes_work) return 'nothing (takes no work)';
  const bits = [];
  bits.push(a.tasks.length ? a.tasks.join(', ') : 'no task');
  if (a.delivers.length) bits.push(`delivers ${a.delivers.join(', ')} (on board)`);
  if (a.end_s !== null) bits.push(`its part ends at +${Math.round(a.end_s)} s`);
  return bits.join(' · ');
}

/** Plans, shows the confirmation, and switches when the operator says so. The plan switched to, or
 * null (cancelled, no plan, or the server refused). */
export async function replanWithConfirmation(ask: ReplanAsk): Promise<PlanDocument | null> {
  let preview = await previewReplan(ask.engine, ask.timeLimitS, ask.vehicles);
  if (!preview) return null;
  return new Promise((resolve) => {
    const body = h('div', { 'data-testid': 'replan-dialog-body' });
    const error = h('p', { class: 'replan-error', 'data-testid': 'replan-error', role: 'alert', hidden: true });
    const cancel = h('button', { class: 'btn', type: 'button', 'data-testid': 'replan-cancel' }, 'Cancel');
    const again = h('button', { class: 'btn', type: 'button', 'data-testid': 'replan-again' }, 'Plan again with the ticked vehicles');
    const ok = h('button', { class: 'btn btn-primary', type: 'button', 'data-testid': 'replan-switch' }, 'Switch to this plan');
    const box = h('div', { class: 'modal modal-wide', role: 'dialog', 'aria-modal': 'true', 'data-testid': 'replan-dialog' },
      h('h3', {}, 'Replan from here: what each vehicle gets'), body, error, h('div', { class: 'modal-buttons' }, cancel, again, ok));
    const backdrop = h('div', { class: 'modal-backdrop' }, box);
    const ticks = new Map<string, HTMLInputElement>();
    let busy = false;
    let refused = false; // the server refused the switch (the fleet moved on): plan again is offered

    let unsubscribe = () => {};
    const close = (result: PlanDocument | null, dismiss: boolean) => {
      unsubscribe();
      backdrop.remove();
      document.removeEventListener('keydown', onKey, true);
      if (dismiss) void dismissProposal();
      resolve(result);
    };
    const onKey = (e: KeyboardEvent) => {
      if (e.key === 'Escape') {
        e.stopPropagation();
        close(null, true);
      }
    };
    const ticked = () => [...ticks.entries()].filter(([, c]) => c.checked).map(([v]) => v).sort();
    const sync = () => {
      const p = preview?.proposal ?? null;
      const changed = !p || ticked().join(',') !== [...p.vehicles].sort().join(',');
      ok.disabled = busy || !p || changed || refused || store.serverDown;
      again.disabled = busy || !ticked().length || store.serverDown;
      again.hidden = !changed && !refused;
    };

    const render = (pv: ReplanPreview) => {
      clear(body);
      ticks.clear();
      const p = pv.proposal ?? null;
      const exec = store.exec;
      const vehicles = Object.keys(exec?.vehicles ?? {}).sort();
      const byVehicle = new Map((p?.assignments ?? []).map((a) => [a.vehicle, a]));
      const takers = new Set(p ? p.vehicles : ask.vehicles ?? []);
      box.dataset.planId = p ? p.plan_id : '';
      if (p) {
        body.append(h('p', { 'data-testid': 'replan-summary-line' }, `Plan ${p.plan_id}, planned from ${fmtClock(p.at_s)}: makespan ${Math.round(p.makespan_s)} s, ends at ${fmtClock(p.predicted_end_s)}. Nothing is sent before you switch.`));
      } else {
        const d = pv.plan.diagnosis?.summary ?? pv.plan.message ?? '';
        body.append(h('p', { class: 'bad', 'data-testid': 'replan-no-plan' }, `No plan (${pv.plan.status})${d ? `: ${d}` : ''}. Tick other vehicles and plan again, or cancel: the current plan goes on.`));
      }
      const rows = vehicles.map((v) => {
        const a = byVehicle.get(v);
        const status = exec?.vehicles[v]?.status;
        const tick = h('input', { type: 'checkbox', 'data-testid': `replan-take-${v}`, 'aria-label': `${v} takes work`, checked: takers.has(v) }) as HTMLInputElement;
        tick.addEventListener('change', sync);
        ticks.set(v, tick);
        return h('tr', { 'data-testid': `replan-vehicle-${v}`, class: a && !a.takes_work ? 'muted' : '' },
          h('td', {}, h('label', { class: 'inline' }, tick, ` ${v}`)),
          h('td', { 'data-testid': `replan-status-${v}` }, statusWords(v, status)),
          h('td', { 'data-testid': `replan-gets-${v}` }, a ? gets(a) : takers.has(v) ? '—' : 'nothing (takes no work)'));
      });
      body.append(h('table', { class: 'grid' }, h('thead', {}, h('tr', {}, h('th', {}, 'takes work'), h('th', {}, 'now'), h('th', {}, 'gets'))), h('tbody', {}, rows)));
      const left = p?.left ?? [];
      if (left.length) {
        const holders = [...new Set(left.map((x) => x.vehicle))].sort();
        body.append(
          h('p', { class: 'flag flag-warn' }, 'Left on board, not collected again and not delivered by this plan:'),
          h('ul', { 'data-testid': 'replan-left' }, left.map((x) => h('li', { 'data-testid': `replan-left-${x.task}` }, x.message))),
          h('div', { class: 'btn-row' }, holders.map((v) => {
            const b = h('button', { class: 'btn btn-small op', type: 'button', 'data-testid': `replan-home-${v}`, title: `Cancel this replan and send ${v} its own plan to its depot` }, `Bring ${v} home instead`);
            b.addEventListener('click', async () => {
              close(null, true);
              if (await bringHome(v)) toast(`${v} is on its way home.`, 'ok');
            });
            return b;
          })),
        );
      }
      sync();
    };

    const planAgain = async () => {
      busy = true;
      error.hidden = true;
      sync();
      const next = await previewReplan(ask.engine, ask.timeLimitS, ticked());
      busy = false;
      if (next) {
        preview = next;
        refused = false;
        render(next);
      } else sync();
    };
    cancel.addEventListener('click', () => close(null, true));
    again.addEventListener('click', () => void planAgain());
    ok.addEventListener('click', async () => {
      const p = preview?.proposal;
      if (!p || !preview) return;
      busy = true;
      sync();
      try {
        const plan = await adoptPlan(preview.plan as PlanDocument);
        close(plan, false);
      } catch (e) {
        // the server's words: not its latest proposal, the fleet moved on since, a vehicle refused it
        error.textContent = `Not switched: ${e instanceof ApiError ? e.detail : String(e)}`;
        error.hidden = false;
        refused = true;
        busy = false;
        sync();
      }
    });
    backdrop.addEventListener('click', (e) => {
      if (e.target === backdrop) close(null, true);
    });
    unsubscribe = store.events.on('server', sync);
    document.addEventListener('keydown', onKey, true);
    document.body.append(backdrop);
    render(preview!);
    ok.focus();
  });
}
