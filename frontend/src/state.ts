// The console's state: the mission being edited (with undo/redo), the plan(s) shown, the
// execution being watched, and who is logged in. Modules read it and listen to its events.
import type {
  Catalogue,
  DiscrepancyRow,
  EngineList,
  ExecutionEvent,
  Mission,
  PlanDocument,
  PlanSummary,
  ReplanProposal,
  Role,
  VehicleState,
} from './api/types';
import { Emitter } from './lib/emitter';
import { defaultMission } from './lib/geo';
import { UndoStack } from './lib/undo';
import { toast } from './ui';

export interface Alert {
  at_s: number;
  message: string;
  delay_s: number | null;
  source: 'server' | 'client';
  vehicle?: string | null;
}

export interface ExecState {
  id: string;
  planId: string;
  status: string;
  simTime: number;
  vehicles: Record<string, VehicleState>;
  events: ExecutionEvent[];
  discrepancy: DiscrepancyRow[];
  alerts: Alert[];
  /** sim time at which each plan of this execution started (the first at 0, replans later) */
  planStart: Record<string, number>;
  /** tasks whose data were delivered (communicate ended) */
  delivered: Set<string>;
  connected: boolean;
  /** the server's latest replan proposal (attached to a drift alert), not switched to */
  proposal: ReplanProposal | null;
}

export interface StoreEvents extends Record<string, unknown> {
  mission: { reason: string };
  selection: string | null;
  role: Role;
  catalogue: Catalogue;
  engines: EngineList;
  plan: PlanDocument | null;
  compare: PlanDocument | null;
  plans: PlanSummary[];
  exec: ExecState | null;
  execTick: ExecState;
  execEvent: { exec: ExecState; event: ExecutionEvent };
  alert: Alert;
  proposal: { exec: ExecState; proposal: ReplanProposal | null };
  saved: string;
  busy: { what: string; on: boolean };
  drawMode: string | null;
}

function clone<T>(x: T): T {
  return JSON.parse(JSON.stringify(x)) as T;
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
  comparePlan: PlanDocument | null = null;
  plans: PlanSummary[] = [];
  exec: ExecState | null = null;
  planning = false;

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

  /** Applies an operator edit; records it for undo. Returns false when refused (read-only). */
  editMission(label: string, fn: (m: Mission) => void): boolean {
    if (this.readOnly) {
      toast('Read-only: log in with the operator token to edit the mission.', 'warn');
      return false;
    }
    const before = clone(this.mission);
    const next = clone(this.mission);
    fn(next);
    if (JSON.stringify(next) === JSON.stringify(before)) return true;
    this.undo.push(before, label);
    this.mission = next;
    if (this.selected && !next.tasks.some((t) => t.id === this.selected) && !next.vehicles.some((v) => v.id === this.selected)) this.selected = null;
    this.events.emit('mission', { reason: label });
    return true;
  }

  /** Replaces the mission (load, import, new). `saved` marks it as identical to the stored one. */
  setMission(m: Mission, id: string | null, opts: { saved: boolean; reason: string; keepUndo?: boolean }): void {
    if (!opts.keepUndo) this.undo.clear();
    else this.undo.push(clone(this.mission), opts.reason);
    this.mission = clone(m);
    this.missionId = id;
    this.savedJson = opts.saved ? JSON.stringify(this.mission) : null;
    this.selected = null;
    this.events.emit('mission', { reason: opts.reason });
  }

  markSaved(id: string): void {
    this.missionId = id;
    this.savedJson = JSON.stringify(this.mission);
    this.events.emit('saved', id);
    this.events.emit('mission', { reason: 'saved' });
  }

  undoEdit(): void {
    if (this.readOnly) return;
    const r = this.undo.undo(clone(this.mission));
    if (!r) return toast('Nothing to undo.', 'info', 1500);
    this.mission = r.value;
    this.events.emit('mission', { reason: `undo ${r.label}` });
    toast(`Undone: ${r.label}`, 'info', 1500);
  }

  redoEdit(): void {
    if (this.readOnly) return;
    const r = this.undo.redo(clone(this.mission));
    if (!r) return toast('Nothing to redo.', 'info', 1500);
    this.mission = r.value;
    this.events.emit('mission', { reason: `redo ${r.label}` });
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
    if (this.comparePlan && plan && this.comparePlan.id === plan.id) this.comparePlan = null;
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

  setExec(exec: ExecState | null): void {
    this.exec = exec;
    this.events.emit('exec', exec);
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
  };
  Object.defineProperty(window, 'pierside', { value: Object.freeze(hook), configurable: false, writable: false });
}
