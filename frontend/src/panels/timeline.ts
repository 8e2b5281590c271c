// Gantt timeline (vis-timeline): one row per vehicle with steps; planned bars by action, the
// compared plan's bars, actual bars from execution events, and a now-line while executing.
import type { DataSet as DataSetT } from 'vis-data';
import * as vis from 'vis-timeline/standalone';
import type { DataGroup, DataItem, TimelineOptions } from 'vis-timeline/standalone';
import 'vis-timeline/styles/vis-timeline-graph2d.min.css';
import type { StepEvent } from '../api/messages';
import type { PlanDocument } from '../api/models';
import { vehicleColor } from '../lib/colors';
import { escapeHtml, fmtClock, fmtDuration, fmtEnergy } from '../lib/format';
import { COMPACT_STEPS, timelineBars } from '../lib/timelinebars';
import { type ExecState, store } from '../state';
import { h } from '../ui';

// the standalone build bundles vis-data; its typings only declare the timeline itself
const { DataSet, Timeline } = vis as unknown as { DataSet: typeof DataSetT; Timeline: typeof vis.Timeline };
type TimelineT = vis.Timeline & { setCustomTimeMarker(title: string, id?: string, editable?: boolean): void };

const BASE = Date.UTC(2000, 0, 1, 0, 0, 0);
const toDate = (s: number) => new Date(BASE + s * 1000);
const toSec = (d: Date | number) => ((typeof d === 'number' ? d : d.valueOf()) - BASE) / 1000;

type Item = DataItem & { id: string; sg: number; task?: string | null; kind: 'plan' | 'cmp' | 'actual' };
type Group = DataGroup & { id: string; order: number };

export class GanttTimeline {
  private items = new DataSet<Item>();
  private groups = new DataSet<Group>();
  private timeline: TimelineT;
  private empty: HTMLElement;
  private hasNow = false;
  private openActual = new Map<string, string>();
  private actualCount = 0;
  private lastTick = 0;

  constructor(private readonly host: HTMLElement) {
    this.empty = h('div', { class: 'timeline-empty', 'data-testid': 'timeline-empty' }, 'No plan yet: the Gantt chart of the plan appears here.');
    const chart = h('div', { class: 'timeline-chart' });
    host.append(this.legend(), chart, this.empty);
    const options: TimelineOptions = {
      stack: false,
      stackSubgroups: true,
      groupOrder: 'order',
      showCurrentTime: false,
      orientation: { axis: 'top', item: 'top' },
      zoomMin: 10_000,
      zoomMax: 1000 * 3600 * 24 * 4,
      min: toDate(-3600),
      start: toDate(-60),
      end: toDate(3600),
      margin: { item: { horizontal: 0, vertical: 3 }, axis: 4 },
      tooltip: { followMouse: true, overflowMethod: 'flip', delay: 150 },
      selectable: true,
      multiselect: false,
      verticalScroll: true,
      maxHeight: '100%',
      height: '100%',
      format: {
        minorLabels: (date: Date) => fmtClock(toSec(new Date(date.valueOf()))),
        majorLabels: () => '',
      },
      groupHeightMode: 'auto',
      xss: { disabled: false, filterOptions: { whiteList: { b: [], br: [], span: ['class'], i: [] } } },
    } as TimelineOptions;
    this.timeline = new Timeline(chart, this.items as never, this.groups as never, options) as TimelineT;
    this.timeline.on('select', (props: { items: string[] }) => {
      const it = props.items[0] ? this.items.get(props.items[0]) : null;
      if (it && it.task) store.select(it.task);
    });
    store.events.on('plan', () => this.render());
    store.events.on('compare', () => this.render());
    store.events.on('exec', (e) => this.onExec(e));
    store.events.on('execTick', (e) => this.onTick(e));
    store.events.on('execEvent', ({ exec, event }) => this.onEvent(exec, event));
    this.render();
  }

  private legend(): HTMLElement {
    const sw = (cls: string, label: string) => h('span', { class: 'legend-item' }, h('i', { class: `legend-swatch ${cls}` }), label);
    return h('div', { class: 'timeline-legend', 'data-testid': 'timeline-legend' }, sw('act-move', 'move'), sw('act-survey', 'survey'), sw('act-sample', 'sample'), sw('act-communicate', 'communicate'), sw('act-survey cmp', 'compared plan'), sw('act-survey actual', 'actual'));
  }

  private offsetOf(plan: PlanDocument): number {
    return store.exec?.planStart[plan.id] ?? 0;
  }

  private planItems(plan: PlanDocument, kind: 'plan' | 'cmp'): Item[] {
    const off = this.offsetOf(plan);
    const steps = plan.steps;
    return timelineBars(steps, steps.length > COMPACT_STEPS).map((b) => {
      const first = steps[b.steps[0]];
      const last = steps[b.steps[b.steps.length - 1]];
      const n = b.steps.length;
      const energy = b.steps.reduce((e, i) => e + steps[i].energy_wh, 0);
      const label = b.lead_s > 0 || b.action !== 'move' ? (n > 1 && !b.task ? `${b.action} ×${n}` : (b.task ?? b.action)) : first.task ? `→ ${first.task}` : 'move';
      const task = b.task ? ` ${escapeHtml(b.task)}` : n > 1 ? ` ×${n}` : '';
      const title = [
        `<b>${escapeHtml(b.action)}</b>${task}`,
        `${escapeHtml(b.vehicle)}${kind === 'cmp' ? ` (compared plan ${escapeHtml(plan.engine)})` : ''}`,
        ...(b.lead_s > 0 ? [`move from ${fmtClock(b.start_s)} (${fmtDuration(b.lead_s)}), then`] : []),
        `start ${fmtClock(b.start_s + b.lead_s)} · duration ${fmtDuration(b.end_s - b.start_s - b.lead_s)}`,
        `energy ${fmtEnergy(energy)}`,
        ...(n > 1 && !b.task ? [`for ${escapeHtml(b.steps.slice(0, 6).map((i) => steps[i].task ?? '?').join(', '))}${n > 6 ? ', …' : ''}`] : []),
        `${escapeHtml(first.from)} → ${escapeHtml(last.to)}`,
      ].join('<br>');
      const span = Math.max(b.end_s - b.start_s, 0.5);
      return {
        id: `${kind}:${plan.id}:${b.steps[0]}`,
        group: b.vehicle,
        subgroup: kind,
        sg: kind === 'plan' ? 0 : 1,
        start: toDate(off + b.start_s),
        end: toDate(off + b.start_s + span),
        content: kind === 'cmp' ? '' : escapeHtml(label),
        title,
        className: `act act-${b.action}${b.lead_s > 0 ? ' lead' : ''}${n > 1 && !b.task ? ' joined' : ''}${kind === 'cmp' ? ' cmp' : ''}`,
        // the folded move's share of the bar, drawn in the move colour (style.css, .vis-item.lead)
        ...(b.lead_s > 0 ? { style: `--lead: ${((100 * b.lead_s) / span).toFixed(1)}%` } : {}),
        type: 'range',
        task: b.task,
        kind,
      };
    });
  }

  private ensureGroup(vehicle: string, order: string[]): void {
    if (this.groups.get(vehicle)) return;
    const color = vehicleColor(vehicle, order);
    const content = h('span', { class: 'tl-group', 'data-testid': `timeline-group-${vehicle}` }, h('i', { class: 'swatch', style: `background:${color}` }), vehicle);
    this.groups.add({ id: vehicle, content, order: order.indexOf(vehicle) < 0 ? 999 : order.indexOf(vehicle), subgroupOrder: 'sg' } as Group);
  }

  render(): void {
    const plan = store.plan;
    const cmp = store.comparePlan;
    const order = (store.planMission ?? store.mission).vehicles.map((v) => v.id);
    const keepActual = this.items.get({ filter: (i: Item) => i.kind === 'actual' });
    // vis-timeline draws a bar added inside the window at once, each with a forced layout (seconds
    // for a plan of thousands of steps); bars that come into view when the window moves are drawn in
    // one batch. So the window is parked before the plan's start while the bars go in, then fitted.
    const window = this.timeline.getWindow();
    this.timeline.setWindow(toDate(-3600), toDate(-3590), { animation: false });
    this.items.clear();
    this.groups.clear();
    const all: Item[] = [];
    if (plan?.status === 'solved') all.push(...this.planItems(plan, 'plan'));
    if (cmp?.status === 'solved') all.push(...this.planItems(cmp, 'cmp'));
    if (store.exec) all.push(...keepActual);
    for (const it of all) this.ensureGroup(String(it.group), order);
    this.items.add(all);
    const noPlan = !plan || plan.status !== 'solved';
    this.empty.hidden = !noPlan || all.length > 0;
    this.empty.textContent = !plan ? 'No plan yet: the Gantt chart of the plan appears here.' : `No timeline: the plan is ${plan.status}.`;
    this.host.dataset.planId = plan?.id ?? '';
    if (all.length) this.fit();
    else this.timeline.setWindow(window.start, window.end, { animation: false });
    if (this.hasNow && store.exec) this.timeline.setCustomTime(toDate(store.exec.simTime), 'now');
  }

  fit(): void {
    let end = 0;
    const p = store.plan;
    const c = store.comparePlan;
    if (p?.makespan_s) end = Math.max(end, this.offsetOf(p) + p.makespan_s);
    if (c?.makespan_s) end = Math.max(end, this.offsetOf(c) + c.makespan_s);
    if (store.exec) end = Math.max(end, store.exec.simTime);
    if (end <= 0) end = 600;
    this.timeline.setWindow(toDate(-end * 0.02), toDate(end * 1.04), { animation: false });
  }

  private onExec(e: ExecState | null): void {
    if (!e) {
      if (this.hasNow) this.timeline.removeCustomTime('now');
      this.hasNow = false;
      this.openActual.clear();
      this.items.remove(this.items.getIds({ filter: (i: Item) => i.kind === 'actual' }));
      return;
    }
    if (!this.hasNow) {
      this.timeline.addCustomTime(toDate(e.simTime), 'now');
      this.timeline.setCustomTimeMarker('now', 'now', false);
      this.hasNow = true;
    }
    this.render();
  }

  private onTick(e: ExecState): void {
    if (!this.hasNow) this.onExec(e);
    this.timeline.setCustomTime(toDate(e.simTime), 'now');
    this.timeline.setCustomTimeMarker(`now ${fmtClock(e.simTime)}`, 'now', false);
    const t = performance.now();
    if (t - this.lastTick < 500) return;
    this.lastTick = t;
    const updates: Partial<Item>[] = [];
    for (const id of this.openActual.values()) {
      const it = this.items.get(id);
      if (it) updates.push({ id, end: toDate(Math.max(e.simTime, toSec(it.start as Date) + 0.5)) });
    }
    if (updates.length) this.items.update(updates as Item[]);
  }

  private onEvent(exec: ExecState, ev: StepEvent): void {
    // a step event names its vehicle and action (the server sets them on start, end, abandoned)
    const vehicle = ev.vehicle;
    const action = ev.action ?? 'step';
    if (vehicle === null) return;
    const key = ev.step != null ? `${ev.plan_id ?? ''}|${vehicle}|${ev.step}` : `${vehicle}|${action}|${ev.task ?? ''}`;
    const order = (store.planMission ?? store.mission).vehicles.map((v) => v.id);
    this.ensureGroup(vehicle, order);
    const plannedTxt = ev.planned_start_s != null ? `planned ${fmtClock(ev.planned_start_s)}${ev.planned_end_s != null ? `–${fmtClock(ev.planned_end_s)}` : ''}` : '';
    if (ev.kind === 'start') {
      const id = `actual:${exec.id}:${++this.actualCount}`;
      this.openActual.set(key, id);
      this.items.add({
        id,
        group: vehicle,
        subgroup: 'actual',
        sg: 2,
        start: toDate(ev.actual_s),
        end: toDate(Math.max(exec.simTime, ev.actual_s + 0.5)),
        content: '',
        title: `<b>actual ${escapeHtml(action)}</b>${ev.task ? ` ${escapeHtml(ev.task)}` : ''}<br>${escapeHtml(vehicle)}<br>started ${fmtClock(ev.actual_s)}<br>${plannedTxt}`,
        className: `act act-${action} actual running`,
        type: 'range',
        task: ev.task ?? null,
        kind: 'actual',
      });
    } else {
      const id = this.openActual.get(key);
      this.openActual.delete(key);
      const drift = ev.planned_end_s != null ? ev.actual_s - ev.planned_end_s : null;
      if (id && this.items.get(id)) {
        const it = this.items.get(id)!;
        const start = toSec(it.start as Date);
        this.items.update({
          id,
          end: toDate(Math.max(ev.actual_s, start + 0.5)),
          className: `act act-${action} actual${ev.kind === 'abandoned' ? ' abandoned' : ''}`,
          title: `<b>actual ${escapeHtml(action)}</b>${ev.task ? ` ${escapeHtml(ev.task)}` : ''}${ev.kind === 'abandoned' ? ' (abandoned)' : ''}<br>${escapeHtml(vehicle)}<br>${fmtClock(start)}–${fmtClock(ev.actual_s)} (${fmtDuration(ev.actual_s - start)})<br>${plannedTxt}${drift !== null ? `<br>drift ${drift >= 0 ? '+' : ''}${Math.round(drift)} s` : ''}`,
        } as Item);
      } else {
        // an end without a start (joined late): draw it from its actual (or planned) start
        const start = ev.actual_start_s ?? ev.planned_start_s ?? ev.actual_s - 1;
        this.items.add({
          id: `actual:${exec.id}:${++this.actualCount}`,
          group: vehicle,
          subgroup: 'actual',
          sg: 2,
          start: toDate(start),
          end: toDate(Math.max(ev.actual_s, start + 0.5)),
          content: '',
          title: `<b>actual ${escapeHtml(action)}</b>${ev.task ? ` ${escapeHtml(ev.task)}` : ''}<br>ended ${fmtClock(ev.actual_s)}<br>${plannedTxt}`,
          className: `act act-${action} actual`,
          type: 'range',
          task: ev.task ?? null,
          kind: 'actual',
        });
      }
    }
  }

  redraw(): void {
    this.timeline.redraw();
  }
}
