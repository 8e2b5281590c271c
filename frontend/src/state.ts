// The console's one store: the mission being edited (with undo/redo), the plans shown, the
// execution watched, the real vehicles heard, and who is logged in. Other modules read it and
// ask for changes through its methods; none changes its state in place. Every change is
// announced on `events`, with a typed cause (never a display string).
import type { ExecutionMessage, ReplanProposal, StepEvent, SystemView } from './api/messages';
import type { Catalogue, ChartView, EngineList, ExecutionView, Mission, PlanDocument, PlanSummary, Role } from './api/models';
import { planChanges, planningKey } from './lib/chart';
import { type Alert, type Applied, type ExecState, type Effect, applyMessage, applyView } from './lib/execstate';
import { Emitter } from './lib/emitter';
import { defaultMission } from './lib/geo';
import { UndoStack } from './lib/undo';
import { toast } from './ui';

export type { Alert, ExecState } from './lib/execstate';

/** Why the mission changed: `replaced` is a different document (load, import, new, replan). */
export type MissionChange = 'edit' | 'undo' | 'redo' | 'replaced' | 'saved' | 'forgotten';

export interface StoreEvents extends Record<string, unknown> {
  /** `label` is the operator's words (the undo label); `change` is what code may branch on */
  mission: { change: MissionChange; label: string };
  selection: string | null;
  role: Role;
  catalogue: Catalogue;
  engines: EngineList;
  plan: PlanDocument | null;
  compare: PlanDocument | null;
  plans: PlanSummary[];
  exec: ExecState | null;
  execTick: ExecState;
  execEvent: { exec: ExecState; event: StepEvent };
  alert: Alert;
  proposal: { exec: ExecState; proposal: ReplanProposal | null };
  systems: readonly SystemView[];
  bindings: Readonly<Record<string, string>>;
  saved: string;
  busy: { what: string; on: boolean };
  drawMode: string | null;
  /** the chart's answer for the mission (depth layer, warnings); null: none yet, or no chart */
  chart: ChartView | null;
  /** the shown plan became stale (true) or fresh again (false) */
  planStale: boolean;
  /** whether the server answers (GET /api/health, the execution's WebSocket) */
  server: ServerStatus;
}

/** ok; unhealthy: it answers but cannot plan; down: it does not answer (nothing sent can work) */
export type ServerStatus = 'unknown' | 'ok' | 'unhealthy' | 'down';

const BINDINGS_KEY = 'pierside.bindings';

function readBindings(): Record<string, string> {
  try {
    const raw: unknown = JSON.parse(globalThis.localStorage?.getItem(BINDINGS_KEY) ?? '{}');
    if (!raw || typeof raw !== 'object' || Array.isArray(raw)) return {};
    return Object.fromEntries(Object.entries(raw).filter((kv): kv is [string, string] => typeof kv[1] === 'string'));
  } catch {
    return {};
  }
}

function clone<T>(x: T): T {
  return JSON.parse(JSON.stringify(x)) as T;
}

/** A copy of a mission whose depth (up to 200,000 soundings) is shared, not copied: an edit replaces
 * `depth` whole, never changes it in place, so the undo stack holds one copy of it, not one a step. */
function cloneMission(m: Mission): Mission {
  const { depth, ...rest } = m;
  const c = clone(rest) as Mission;
  if (depth !== undefined) c.depth = depth;
  return c;
}

function sameMission(a: Mission, b: Mission): boolean {
  if (a.depth !== b.depth) return JSON.stringify(a) === JSON.stringify(b);
  return JSON.stringify({ ...a, depth: null }) === JSON.stringify({ ...b, depth: null });
}

class Store {
  readonly events = new Emitter<StoreEvents>();
  readonly undo = new UndoStack<Mission>();

  catalogue: Catalogue = {};
  engines: EngineList = { engines: [], auto: null };
  mission: Mission = defaultMission();
  missionId: string | null = null;
  private savedJson: string | null = null;
  selected: string | null = null;
  role: Role = 'anonymous';
  roleVerified = false;

  plan: PlanDocument | null = null;
  /** the mission document the shown plan was made for (batteries, task geometry) */
  planMission: Mission | null = null;
  private planKey: string | null = null;
  /** whether the mission changed since the shown plan was made for it (a task, the fleet, a keep-out
   * area, the depth): the plan no longer fits it, the operator plans again */
  planStale = false;
  /** the chart's answer for the mission being edited (POST /api/tools/chart) */
  chart: ChartView | null = null;
  comparePlan: PlanDocument | null = null;
  plans: PlanSummary[] = [];
  exec: ExecState | null = null;
  planning = false;
  /** client drift threshold, s: an action starting or ending later (or earlier) than this raises an alert */
  driftThresholdS = 120;
  drawMode: string | null = null;
  /** the IMC systems heard (GET /api/systems); empty when no IMC link is configured */
  systems: readonly SystemView[] = [];
  /** why the systems could not be read (null: read, maybe empty) */
  systemsError: string | null = null;
  /** plan vehicle -> the system it is to be dispatched to (kept in this browser across reloads) */
  bindings: Readonly<Record<string, string>> = readBindings();
  serverStatus: ServerStatus = 'unknown';

  /** the server does not answer: what would be sent to it (dispatch, stop, replan) cannot work */
  get serverDown(): boolean {
    return this.serverStatus === 'down';
  }

  setServerStatus(status: ServerStatus): void {
    if (status === this.serverStatus) return;
    this.serverStatus = status;
    this.events.emit('server', status);
  }

  /** What changed since the shown plan was made, in words ([]: nothing, or no plan of this mission). */
  planChanges(): string[] {
    return this.planStale && this.planMission ? planChanges(this.planMission, this.mission) : [];
  }

  private checkStale(): void {
    // a plan of another mission (a replan's, one being compared) is not this mission's to go stale
    const mine = !!this.plan && !!this.planMission && this.plan.mission_id === this.missionId;
    const stale = mine && this.planKey !== null && planningKey(this.mission) !== this.planKey;
    if (stale !== this.planStale) {
      this.planStale = stale;
      this.events.emit('planStale', stale);
    }
  }

  private missionChanged(change: MissionChange, label: string): void {
    this.checkStale();
    this.events.emit('mission', { change, label });
  }

  setChart(c: ChartView | null): void {
    this.chart = c;
    this.events.emit('chart', c);
  }

  get readOnly(): boolean {
    return this.role !== 'operator';
  }

  get dirty(): boolean {
    return this.savedJson !== JSON.stringify(this.mission);
  }

  /** Payload catalogue: the server's built-ins, overridden and extended by mission.payloads. */
  fullCatalogue(m: Mission = this.mission): Catalogue {
    return { ...this.catalogue, ...(m.payloads ?? {}) };
  }

  setCatalogue(c: Catalogue): void {
    this.catalogue = c;
    this.events.emit('catalogue', c);
  }

  setEngines(e: EngineList): void {
    this.engines = e;
    this.events.emit('engines', e);
  }

  setBusy(what: string, on: boolean): void {
    if (what === 'plan') this.planning = on;
    this.events.emit('busy', { what, on });
  }

  setDriftThreshold(s: number): void {
    this.driftThresholdS = s;
  }

  setDrawMode(mode: string | null): void {
    this.drawMode = mode;
    this.events.emit('drawMode', mode);
  }

  /** Applies an operator edit; records it for undo. Returns false when refused (read-only). */
  editMission(label: string, fn: (m: Mission) => void): boolean {
    if (this.readOnly) {
      toast('Read-only: log in with the operator token to edit the mission.', 'warn');
      return false;
    }
    const before = cloneMission(this.mission);
    const next = cloneMission(this.mission);
    fn(next);
    if (sameMission(next, before)) return true;
    this.undo.push(before, label);
    this.mission = next;
    if (this.selected && !next.tasks.some((t) => t.id === this.selected) && !next.vehicles.some((v) => v.id === this.selected)) this.selected = null;
    this.missionChanged('edit', label);
    return true;
  }

  /** Replaces the mission (load, import, new, replan). `saved` marks it as identical to the stored one. */
  setMission(m: Mission, id: string | null, opts: { saved: boolean; label: string; keepUndo?: boolean }): void {
    if (!opts.keepUndo) this.undo.clear();
    else this.undo.push(cloneMission(this.mission), opts.label);
    this.mission = cloneMission(m);
    this.missionId = id;
    this.savedJson = opts.saved ? JSON.stringify(this.mission) : null;
    this.selected = null;
    this.missionChanged('replaced', opts.label);
  }

  /** The mission was stored as `id`; `same` when the editor still holds what was sent. */
  markSaved(id: string, same = true): void {
    this.missionId = id;
    if (same) this.savedJson = JSON.stringify(this.mission);
    this.events.emit('saved', id);
    if (same) this.missionChanged('saved', 'saved');
  }

  /** The stored mission is gone (deleted on the server): the editor keeps it, unsaved. */
  forgetMissionId(): void {
    this.missionId = null;
    this.savedJson = null;
    this.missionChanged('forgotten', 'deleted on server');
  }

  undoEdit(): void {
    if (this.readOnly) return;
    const r = this.undo.undo(cloneMission(this.mission));
    if (!r) return toast('Nothing to undo.', 'info', 1500);
    this.mission = r.value;
    this.missionChanged('undo', r.label);
    toast(`Undone: ${r.label}`, 'info', 1500);
  }

  redoEdit(): void {
    if (this.readOnly) return;
    const r = this.undo.redo(cloneMission(this.mission));
    if (!r) return toast('Nothing to redo.', 'info', 1500);
    this.mission = r.value;
    this.missionChanged('redo', r.label);
    toast(`Redone: ${r.label}`, 'info', 1500);
  }

  select(id: string | null): void {
    if (this.selected === id) return;
    this.selected = id;
    this.events.emit('selection', id);
  }

  setRole(role: Role, verified: boolean): void {
    this.role = role;
    this.roleVerified = verified;
    this.events.emit('role', role);
  }

  setPlan(plan: PlanDocument | null, planMission: Mission | null): void {
    this.plan = plan;
    this.planMission = planMission;
    this.planKey = planMission ? planningKey(planMission) : null;
    if (this.comparePlan && plan && this.comparePlan.id === plan.id) this.comparePlan = null;
    // stale before the plan is announced, so that what draws it knows
    this.checkStale();
    this.events.emit('plan', plan);
  }

  setCompare(plan: PlanDocument | null): void {
    this.comparePlan = plan;
    this.events.emit('compare', plan);
  }

  setPlans(plans: PlanSummary[]): void {
    this.plans = plans;
    this.events.emit('plans', plans);
  }

  // -- the execution watched --

  /** Starts watching `exec` (or stops, with null); replays its step events to the listeners. */
  setExec(exec: ExecState | null): void {
    this.exec = exec;
    this.events.emit('exec', exec);
    if (exec) {
      this.events.emit('execTick', exec);
      for (const ev of exec.events) this.events.emit('execEvent', { exec, event: ev });
    }
  }

  /** Changes the watched execution `id` (ignored when another one is watched meanwhile). */
  updateExec(id: string, fn: (e: ExecState) => ExecState): ExecState | null {
    if (!this.exec || this.exec.id !== id) return null;
    this.exec = fn(this.exec);
    this.events.emit('exec', this.exec);
    return this.exec;
  }

  /** A server message for the watched execution `id`: applied, announced; the effects that are
   * not the store's (toasts, a plan to show, a stream to close) are returned to the caller. */
  applyExecMessage(id: string, msg: ExecutionMessage, thresholdS: number): Applied | null {
    if (!this.exec || this.exec.id !== id) return null;
    const r = applyMessage(this.exec, msg, thresholdS);
    this.exec = r.exec;
    this.announce(r.exec, r.effects, msg.type === 'state');
    return r;
  }

  /** An execution document (polling, abort's answer) for the watched execution `id`. */
  applyExecView(id: string, doc: ExecutionView): Effect[] {
    if (!this.exec || this.exec.id !== id) return [];
    const effects: Effect[] = [];
    this.exec = applyView(this.exec, doc, effects);
    this.announce(this.exec, effects, true);
    return effects;
  }

  private announce(exec: ExecState, effects: Effect[], tick: boolean): void {
    for (const e of effects) {
      if (e.kind === 'event') this.events.emit('execEvent', { exec, event: e.event });
      else if (e.kind === 'alert') this.events.emit('alert', e.alert);
      else if (e.kind === 'proposal') this.events.emit('proposal', { exec, proposal: e.proposal });
    }
    if (tick) this.events.emit('execTick', exec);
    if (!tick || effects.length) this.events.emit('exec', exec);
  }

  // -- real vehicles --

  setSystems(systems: readonly SystemView[], error: string | null): void {
    this.systems = systems;
    this.systemsError = error;
    this.events.emit('systems', systems);
  }

  /** Binds plan vehicle `vehicle` to system `system` (null: unbound). */
  bind(vehicle: string, system: string | null): void {
    const next = { ...this.bindings };
    if (system) next[vehicle] = system;
    else delete next[vehicle];
    this.bindings = next;
    try {
      localStorage.setItem(BINDINGS_KEY, JSON.stringify(next));
    } catch {
      /* private mode: kept for this page only */
    }
    this.events.emit('bindings', next);
  }
}

export const store = new Store();

/** Read-only accessors for end-to-end tests (window.pierside). */
export function installTestHook(): void {
  const hook = {
    get mission(): Mission {
      return clone(store.mission);
    },
    missionJson: (): string => JSON.stringify(store.mission),
    get missionId(): string | null {
      return store.missionId;
    },
    get planId(): string | null {
      return store.plan?.id ?? null;
    },
    get plan(): PlanDocument | null {
      return store.plan ? clone(store.plan) : null;
    },
    get comparePlanId(): string | null {
      return store.comparePlan?.id ?? null;
    },
    /** where the compared plan starts on the timeline, s (a replan proposal starts at its at_s) */
    get compareOffset(): number | null {
      const c = store.comparePlan;
      return c ? store.exec?.planStart[c.id] ?? 0 : null;
    },
    get proposal(): ReplanProposal | null {
      return store.exec?.proposal ? clone(store.exec.proposal) : null;
    },
    get executionId(): string | null {
      return store.exec?.id ?? null;
    },
    get executionStatus(): string | null {
      return store.exec?.status ?? null;
    },
    get simTime(): number | null {
      return store.exec?.simTime ?? null;
    },
    get role(): Role {
      return store.role;
    },
    get dirty(): boolean {
      return store.dirty;
    },
    get selected(): string | null {
      return store.selected;
    },
    get planning(): boolean {
      return store.planning;
    },
    /** whether the shown plan was made for the mission as it was before an edit */
    get planStale(): boolean {
      return store.planStale;
    },
    /** the chart's answer for the mission (depth bands, warnings) */
    get chart(): ChartView | null {
      return store.chart ? clone(store.chart) : null;
    },
    get systems(): SystemView[] {
      return clone([...store.systems]);
    },
    get bindings(): Record<string, string> {
      return { ...store.bindings };
    },
    get serverStatus(): ServerStatus {
      return store.serverStatus;
    },
  };
  Object.defineProperty(window, 'pierside', { value: Object.freeze(hook), configurable: false, writable: false });
}
