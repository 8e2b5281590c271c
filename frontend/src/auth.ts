// Login box: the operator pastes the bearer token; it is checked with /api/auth/whoami and kept
// in localStorage. Without a valid operator token the console is a read-only view.
import { ApiError, api, setTokenProvider } from './api/client';
import type { Role } from './api/models';
import { store } from './state';
import { h, toast } from './ui';

const KEY = 'pierside.token';

export function getToken(): string | null {
  try {
    return localStorage.getItem(KEY);
  } catch {
    return null;
  }
}

function setToken(t: string | null): void {
  try {
    if (t) localStorage.setItem(KEY, t);
    else localStorage.removeItem(KEY);
  } catch {
    /* private mode: keep it in memory only */
  }
  memoryToken = t;
}

let memoryToken: string | null = null;

async function verify(token: string | null): Promise<{ role: Role; verified: boolean; why?: string }> {
  if (!token) return { role: 'anonymous', verified: true };
  try {
    const r = await api.whoami(token);
    const role: Role = r.role === 'operator' || r.role === 'observer' ? r.role : 'anonymous';
    return { role, verified: true };
  } catch (e) {
    if (e instanceof ApiError && (e.status === 401 || e.status === 403)) return { role: 'anonymous', verified: true, why: 'the server refused this token' };
    return { role: 'anonymous', verified: false, why: e instanceof Error ? e.message : String(e) };
  }
}

export function initAuth(container: HTMLElement): void {
  setTokenProvider(() => memoryToken ?? getToken());
  memoryToken = getToken();

  const input = h('input', {
    type: 'password',
    placeholder: 'operator token',
    autocomplete: 'off',
    spellcheck: 'false',
    'data-testid': 'login-token',
    'aria-label': 'Operator token',
  }) as HTMLInputElement;
  const loginBtn = h('button', { class: 'btn', 'data-testid': 'login-button', type: 'submit' }, 'Log in');
  const logoutBtn = h('button', { class: 'btn btn-quiet', 'data-testid': 'logout-button', type: 'button' }, 'Log out');
  const roleBadge = h('span', { class: 'role-badge', 'data-testid': 'role-badge' });
  const readonly = h('span', { class: 'readonly-badge', 'data-testid': 'readonly-badge', title: 'Log in with the operator token to edit, plan and dispatch' }, 'READ-ONLY');
  const form = h('form', { class: 'login', 'data-testid': 'login-form' }, input, loginBtn);
  container.append(readonly, roleBadge, form, logoutBtn);

  const render = () => {
    const op = store.role === 'operator';
    readonly.hidden = op;
    roleBadge.textContent = store.role === 'anonymous' ? '' : `${store.role}${store.roleVerified ? '' : ' (unchecked)'}`;
    roleBadge.hidden = store.role === 'anonymous';
    const hasToken = !!(memoryToken ?? getToken());
    form.hidden = hasToken && store.role !== 'anonymous';
    logoutBtn.hidden = !hasToken;
    document.body.classList.toggle('is-readonly', !op);
  };
  store.events.on('role', render);

  form.addEventListener('submit', async (ev) => {
    ev.preventDefault();
    const t = input.value.trim();
    if (!t) {
      toast('Paste the operator token first.', 'warn');
      return;
    }
    loginBtn.setAttribute('disabled', '');
    const r = await verify(t);
    loginBtn.removeAttribute('disabled');
    if (r.role === 'anonymous') {
      toast(`Login failed: ${r.why ?? 'token not recognised'}.`, 'error');
      return;
    }
    setToken(t);
    input.value = '';
    store.setRole(r.role, r.verified);
    toast(r.role === 'operator' ? `Logged in as operator${r.verified ? '' : ` (${r.why})`}.` : `Logged in as ${r.role}: read-only.`, r.role === 'operator' ? 'ok' : 'warn');
  });
  logoutBtn.addEventListener('click', () => {
    setToken(null);
    store.setRole('anonymous', true);
    toast('Logged out: the console is read-only.', 'info');
  });

  render();
  void (async () => {
    const r = await verify(memoryToken);
    if (r.role === 'anonymous' && memoryToken && r.verified) {
      setToken(null);
      toast('The stored token is no longer valid: log in again.', 'warn');
    }
    store.setRole(r.role, r.verified);
  })();
}

/** Called when a mutating request was answered 401: the token is stale. */
export function tokenRejected(): void {
  if (store.role !== 'anonymous') store.setRole('anonymous', true);
}

export function currentToken(): string | null {
  return memoryToken ?? getToken();
}
