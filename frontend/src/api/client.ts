// HTTP client for the Pierside API (same origin). Every call is relative to the page, so the
// console never talks to anything but the server that served it.
import type { FleetDispatchRequest, PreflightReport, StoredExecutionMessage, SystemView } from './messages';
import type {
  Catalogue,
  ChartRequest,
  ChartView,
  CoverageRequest,
  CoverageResult,
  DepthAnswer,
  DepthFormat,
  DepthImport,
  DepthRequest,
  DispatchRequest,
  EngineList,
  Evaluation,
  ExecutionSummary,
  ExecutionView,
  Health,
  KeepOutImport,
  Mission,
  MissionSummary,
  PddlTexts,
  PlanDocument,
  PlanSummary,
  ReplanPreview,
  ReplanPreviewRequest,
  ReplanRequest,
  Solving,
  StoredMission,
  ValidationDetail,
  WhoAmI,
} from './models';

export class ApiError extends Error {
  readonly status: number;
  readonly detail: string;
  readonly fields: ValidationDetail[];
  readonly retryAfterS: number | null;

  constructor(status: number, detail: string, fields: ValidationDetail[] = [], retryAfterS: number | null = null) {
    super(detail);
    this.name = 'ApiError';
    this.status = status;
    this.detail = detail;
    this.fields = fields;
    this.retryAfterS = retryAfterS;
  }
}

/** Turns a FastAPI `loc` into words: ["body","tasks",0,"payload"] -> "tasks[0].payload". */
export function formatLoc(loc: (string | number)[]): string {
  const parts = loc[0] === 'body' ? loc.slice(1) : loc;
  let out = '';
  for (const p of parts) {
    if (typeof p === 'number') out += `[${p}]`;
    else out += out ? `.${p}` : p;
  }
  return out || '(request)';
}

/** Reads an error body of any of the shapes the server uses into an ApiError. */
export function parseErrorBody(status: number, body: unknown, retryAfter: string | null): ApiError {
  const retry = retryAfter !== null && retryAfter !== '' && Number.isFinite(Number(retryAfter)) ? Number(retryAfter) : null;
  let detail = `HTTP ${status}`;
  let fields: ValidationDetail[] = [];
  if (body && typeof body === 'object' && 'detail' in body) {
    const d = (body as { detail: unknown }).detail;
    if (typeof d === 'string') detail = d;
    else if (Array.isArray(d)) {
      fields = d
        .filter((x): x is ValidationDetail => !!x && typeof x === 'object' && 'msg' in x)
        .map((x) => ({ loc: Array.isArray(x.loc) ? x.loc : [], msg: String(x.msg), type: x.type }));
      detail = fields.map((f) => `${formatLoc(f.loc)}: ${f.msg}`).join('; ') || detail;
    } else if (d && typeof d === 'object') {
      detail = JSON.stringify(d);
    }
  } else if (typeof body === 'string' && body.trim()) {
    detail = body.trim().slice(0, 300);
  }
  return new ApiError(status, detail, fields, retry);
}

type TokenProvider = () => string | null;
let tokenProvider: TokenProvider = () => null;
export function setTokenProvider(p: TokenProvider): void {
  tokenProvider = p;
}

export interface RequestOptions {
  body?: unknown;
  /** a body sent as it is (a file's text), with its content type */
  raw?: { data: Blob | string; type: string };
  token?: string | null;
  signal?: AbortSignal;
}

async function request<T>(method: string, path: string, opts: RequestOptions = {}): Promise<T> {
  const headers: Record<string, string> = { Accept: 'application/json' };
  const token = opts.token !== undefined ? opts.token : tokenProvider();
  if (token) headers.Authorization = `Bearer ${token}`;
  let body: BodyInit | undefined;
  if (opts.raw !== undefined) {
    headers['Content-Type'] = opts.raw.type;
    body = opts.raw.data;
  } else if (opts.body !== undefined) {
    headers['Content-Type'] = 'application/json';
    body = JSON.stringify(opts.body);
  }
  let res: Response;
  try {
    res = await fetch(path, { method, headers, body, signal: opts.signal, cache: 'no-store' });
  } catch (e) {
    if (e instanceof DOMException && e.name === 'AbortError') throw e;
    throw new ApiError(0, `cannot reach the server (${(e as Error).message})`);
  }
  const text = await res.text();
  let parsed: unknown = undefined;
  if (text) {
    try {
      parsed = JSON.parse(text);
    } catch {
      parsed = text;
    }
  }
  if (!res.ok) throw parseErrorBody(res.status, parsed, res.headers.get('Retry-After'));
  return parsed as T;
}

async function requestBlob(path: string): Promise<Blob> {
  const headers: Record<string, string> = {};
  const token = tokenProvider();
  if (token) headers.Authorization = `Bearer ${token}`;
  const res = await fetch(path, { headers, cache: 'no-store' });
  if (!res.ok) {
    const text = await res.text();
    let parsed: unknown = text;
    try {
      parsed = JSON.parse(text);
    } catch {
      /* plain text */
    }
    throw parseErrorBody(res.status, parsed, res.headers.get('Retry-After'));
  }
  return res.blob();
}

const enc = encodeURIComponent;

export const api = {
  health: (signal?: AbortSignal) => request<Health>('GET', 'api/health', { signal }),
  whoami: (token: string | null) => request<WhoAmI>('GET', 'api/auth/whoami', { token }),
  payloads: () => request<Catalogue>('GET', 'api/payloads'),
  engines: () => request<EngineList>('GET', 'api/engines'),

  listMissions: () => request<MissionSummary[]>('GET', 'api/missions'),
  getMission: (id: string) => request<StoredMission>('GET', `api/missions/${enc(id)}`),
  createMission: (m: Mission) => request<StoredMission>('POST', 'api/missions', { body: m }),
  updateMission: (id: string, m: Mission) => request<StoredMission>('PUT', `api/missions/${enc(id)}`, { body: m }),
  deleteMission: (id: string) => request<unknown>('DELETE', `api/missions/${enc(id)}`),

  listPlans: (missionId: string) => request<PlanSummary[]>('GET', `api/missions/${enc(missionId)}/plans`),
  plan: (missionId: string, engine: string, timeLimitS: number) =>
    request<PlanDocument>('POST', `api/missions/${enc(missionId)}/plans`, {
      body: { engine, time_limit_s: timeLimitS },
    }),
  /** 202 with `Solving` while it is being solved */
  getPlan: (id: string) => request<PlanDocument | Solving>('GET', `api/plans/${enc(id)}`),
  cancelPlan: (id: string) => request<unknown>('POST', `api/plans/${enc(id)}/cancel`),
  pddl: (id: string) => request<PddlTexts>('GET', `api/plans/${enc(id)}/pddl`),
  imcUrl: (planId: string, vehicle: string) => `api/plans/${enc(planId)}/vehicles/${enc(vehicle)}/imc`,
  imc: (planId: string, vehicle: string) => requestBlob(`api/plans/${enc(planId)}/vehicles/${enc(vehicle)}/imc`),

  coverage: (req: CoverageRequest, signal?: AbortSignal) =>
    request<CoverageResult>('POST', 'api/coverage', { body: req, signal }),

  /** the depth layer and the chart's warnings for a mission (nothing stored) */
  chart: (req: ChartRequest, signal?: AbortSignal) => request<ChartView>('POST', 'api/tools/chart', { body: req, signal }),
  /** the depth at points (null: unknown there) */
  depth: (req: DepthRequest, signal?: AbortSignal) => request<DepthAnswer>('POST', 'api/tools/depth', { body: req, signal }),
  /** soundings read from a depth file (DUNE bathymetry ini, XYZ, a grid), sent as it is */
  importDepth: (format: DepthFormat, filename: string, data: Blob | string) =>
    request<DepthImport>('POST', `api/tools/import-depth?format=${enc(format)}&filename=${enc(filename)}`, { raw: { data, type: 'application/octet-stream' } }),
  /** keep-out areas read from a GeoJSON file, sent as it is */
  importKeepOut: (filename: string, data: Blob | string) =>
    request<KeepOutImport>('POST', `api/tools/import-keep-out?filename=${enc(filename)}`, { raw: { data, type: 'application/geo+json' } }),

  dispatch: (planId: string, body: DispatchRequest) =>
    request<ExecutionView>('POST', `api/plans/${enc(planId)}/executions`, { body }),
  dispatchFleet: (planId: string, body: FleetDispatchRequest) =>
    request<ExecutionView>('POST', `api/plans/${enc(planId)}/executions`, { body }),
  /** the pre-flight checklist of dispatching to real vehicles with these bindings (nothing stored) */
  preflight: (planId: string, body: FleetDispatchRequest) =>
    request<PreflightReport>('POST', `api/plans/${enc(planId)}/preflight`, { body }),
  getExecution: (id: string) => request<ExecutionView>('GET', `api/executions/${enc(id)}`),
  executionEvents: (id: string) => request<StoredExecutionMessage[]>('GET', `api/executions/${enc(id)}/events`),
  listExecutions: (status?: string) => request<ExecutionSummary[]>('GET', `api/executions${status ? `?status=${enc(status)}` : ''}`),
  evaluate: (planId: string, runs: number, sea: string, seed: number) =>
    request<Evaluation>('GET', `api/plans/${enc(planId)}/evaluate?runs=${runs}&sea=${enc(sea)}&seed=${seed}`),
  /** every vehicle, or only `vehicles` (a real fleet's) */
  abort: (id: string, vehicles?: string[]) =>
    request<ExecutionView>('POST', `api/executions/${enc(id)}/abort`, vehicles ? { body: { vehicles } } : {}),
  replan: (id: string, body: ReplanRequest) =>
    request<PlanDocument>('POST', `api/executions/${enc(id)}/replan`, { body }),
  /** a replan to confirm: the plan and what each vehicle gets, not switched to */
  previewReplan: (id: string, body: ReplanPreviewRequest) =>
    request<ReplanPreview>('POST', `api/executions/${enc(id)}/replan/preview`, { body }),
  /** switch to the execution's latest proposal (409 when the fleet moved on since it was planned) */
  switchPlan: (id: string, planId: string) =>
    request<ExecutionView>('POST', `api/executions/${enc(id)}/switch`, { body: { plan_id: planId } }),
  dismissProposal: (id: string) => request<ExecutionView>('DELETE', `api/executions/${enc(id)}/proposal`),
  /** a stopped or failed vehicle's own plan to its depot, delivering what it holds */
  bringHome: (id: string, vehicle: string) =>
    request<ExecutionView>('POST', `api/executions/${enc(id)}/vehicles/${enc(vehicle)}/home`),
  systems: () => request<SystemView[]>('GET', 'api/systems'),
};

/** ws(s)://host/<path> for the page's own origin, with the token as ?token= when given. */
export function wsUrl(path: string, token: string | null): string {
  const proto = location.protocol === 'https:' ? 'wss:' : 'ws:';
  // resolve relative to the page so a console served under a prefix still works
  const base = new URL(path, location.href);
  const url = `${proto}//${base.host}${base.pathname}`;
  return token ? `${url}?token=${enc(token)}` : url;
}
