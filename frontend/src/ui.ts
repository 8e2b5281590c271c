// Small DOM helpers: element builder, toasts, file pick and download. No framework.
import { ApiError } from './api/client';

type Child = Node | string | number | null | undefined | false;
type Attrs = Record<string, string | number | boolean | null | undefined | EventListener>;

export function h<K extends keyof HTMLElementTagNameMap>(tag: K, attrs: Attrs = {}, ...children: (Child | Child[])[]): HTMLElementTagNameMap[K] {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === null || v === undefined || v === false) continue;
    if (k.startsWith('on') && typeof v === 'function') {
      el.addEventListener(k.slice(2).toLowerCase(), v as EventListener);
    } else if (k === 'class') {
      el.className = String(v);
    } else if (k === 'text') {
      el.textContent = String(v);
    } else if (k === 'value' && 'value' in el) {
      (el as HTMLInputElement).value = String(v);
    } else if (k === 'checked' && 'checked' in el) {
      (el as HTMLInputElement).checked = Boolean(v);
    } else if (v === true) {
      el.setAttribute(k, '');
    } else {
      el.setAttribute(k, String(v));
    }
  }
  append(el, children);
  return el;
}

function append(el: HTMLElement, children: (Child | Child[])[]): void {
  for (const c of children) {
    if (Array.isArray(c)) append(el, c);
    else if (c === null || c === undefined || c === false) continue;
    else el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
}

export function clear(el: HTMLElement): void {
  while (el.firstChild) el.removeChild(el.firstChild);
}

export function $(sel: string, root: ParentNode = document): HTMLElement {
  const el = root.querySelector(sel);
  if (!el) throw new Error(`missing element ${sel}`);
  return el as HTMLElement;
}

let toastBox: HTMLElement | null = null;
export type ToastKind = 'info' | 'ok' | 'warn' | 'error';

export function toast(message: string, kind: ToastKind = 'info', ms = kind === 'error' ? 9000 : 4500): void {
  if (!toastBox) {
    toastBox = h('div', { class: 'toasts', 'data-testid': 'toasts', role: 'status', 'aria-live': 'polite' });
    document.body.append(toastBox);
  }
  const t = h('div', { class: `toast toast-${kind}`, 'data-testid': `toast-${kind}` }, message);
  t.addEventListener('click', () => t.remove());
  toastBox.append(t);
  window.setTimeout(() => t.remove(), ms);
}

/** Shows an error in words: validation problems field by field, auth problems as such. */
export function reportError(e: unknown, what: string): void {
  if (e instanceof ApiError) {
    if (e.status === 401) toast(`${what}: the server refused the token (401). Log in again with the operator token.`, 'error');
    else if (e.status === 503) toast(`${what}: the planner is busy${e.retryAfterS ? `, try again in ${e.retryAfterS} s` : ''}.`, 'warn');
    else if (e.status === 0) toast(`${what}: ${e.detail}`, 'error');
    else toast(`${what}: ${e.detail}`, 'error');
  } else if (e instanceof DOMException && e.name === 'AbortError') {
    /* cancelled on purpose */
  } else {
    toast(`${what}: ${(e as Error)?.message ?? String(e)}`, 'error');
  }
  console.warn(what, e);
}

export function download(filename: string, data: Blob | string, type = 'application/octet-stream'): void {
  const blob = typeof data === 'string' ? new Blob([data], { type }) : data;
  const url = URL.createObjectURL(blob);
  const a = h('a', { href: url, download: filename, style: 'display:none' });
  document.body.append(a);
  a.click();
  window.setTimeout(() => {
    URL.revokeObjectURL(url);
    a.remove();
  }, 1000);
}

/** Opens the file chooser; resolves with the file's text, or null when cancelled. */
export function pickFile(accept: string, testid: string): Promise<{ name: string; text: string } | null> {
  return new Promise((resolve) => {
    const input = h('input', { type: 'file', accept, style: 'display:none', 'data-testid': testid });
    document.body.append(input);
    input.addEventListener('change', async () => {
      const f = input.files?.[0];
      input.remove();
      if (!f) return resolve(null);
      resolve({ name: f.name, text: await f.text() });
    });
    input.addEventListener('cancel', () => {
      input.remove();
      resolve(null);
    });
    input.click();
  });
}

/** Opens the file chooser; resolves with the File itself (for binary files), or null when cancelled. */
export function pickLocalFile(accept: string, testid: string): Promise<File | null> {
  return new Promise((resolve) => {
    const input = h('input', { type: 'file', accept, style: 'display:none', 'data-testid': testid });
    document.body.append(input);
    input.addEventListener('change', () => {
      const f = input.files?.[0] ?? null;
      input.remove();
      resolve(f);
    });
    input.addEventListener('cancel', () => {
      input.remove();
      resolve(null);
    });
    input.click();
  });
}

export function numberInput(attrs: Attrs & { value: number | string }, onCommit: (v: number) => void): HTMLInputElement {
  const el = h('input', { type: 'number', inputmode: 'decimal', ...attrs }) as HTMLInputElement;
  el.addEventListener('change', () => {
    const v = Number(el.value);
    if (el.value.trim() === '' || !Number.isFinite(v)) {
      el.classList.add('invalid');
      return;
    }
    el.classList.remove('invalid');
    onCommit(v);
  });
  return el;
}

export function section(id: string, title: string, ...body: (Child | Child[])[]): HTMLElement {
  return h('section', { class: 'panel', id: `panel-${id}`, 'data-testid': `panel-${id}` }, h('h2', {}, title), ...body);
}

/** Enables or disables all operator controls inside root (those marked with .op). */
export function setOperatorControls(root: ParentNode, enabled: boolean): void {
  root.querySelectorAll<HTMLInputElement | HTMLButtonElement | HTMLSelectElement>('.op').forEach((el) => {
    el.disabled = !enabled || el.dataset.blocked === '1';
    if (el.dataset.title === undefined) el.dataset.title = el.title;
    el.title = enabled ? el.dataset.title : 'read-only: log in with the operator token';
  });
}

/** Shows `box` on a backdrop until OK (or Enter), Cancel, Esc or a click beside it: resolves
 * with `answer()` for OK, `dismissed` otherwise. The one modal plumbing of both dialogs below. */
function openModal<T>(box: HTMLElement, ok: HTMLElement, cancel: HTMLElement, focus: HTMLElement, answer: () => T, dismissed: T): Promise<T> {
  return new Promise((resolve) => {
    const backdrop = h('div', { class: 'modal-backdrop' }, box);
    const done = (v: T) => {
      backdrop.remove();
      document.removeEventListener('keydown', onKey, true);
      resolve(v);
    };
    const onKey = (e: KeyboardEvent) => {
      if (e.key === 'Escape') {
        e.stopPropagation();
        done(dismissed);
      } else if (e.key === 'Enter') {
        e.stopPropagation();
        e.preventDefault();
        done(answer());
      }
    };
    ok.addEventListener('click', () => done(answer()));
    cancel.addEventListener('click', () => done(dismissed));
    backdrop.addEventListener('click', (e) => {
      if (e.target === backdrop) done(dismissed);
    });
    document.addEventListener('keydown', onKey, true);
    document.body.append(backdrop);
    focus.focus();
    if (focus instanceof HTMLInputElement) focus.select();
  });
}

/** An in-page confirmation (native dialogs are blocked in some kiosks and headless runs). */
export function confirmDialog(message: string | Node, okLabel = 'OK', danger = false): Promise<boolean> {
  const ok = h('button', { class: `btn ${danger ? 'btn-danger' : 'btn-primary'}`, 'data-testid': 'confirm-ok', type: 'button' }, okLabel);
  const cancel = h('button', { class: 'btn', 'data-testid': 'confirm-cancel', type: 'button' }, 'Cancel');
  const box = h('div', { class: 'modal', role: 'dialog', 'aria-modal': 'true', 'data-testid': 'confirm-dialog' }, typeof message === 'string' ? h('p', {}, message) : message, h('div', { class: 'modal-buttons' }, cancel, ok));
  return openModal(box, ok, cancel, ok, () => true, false);
}

/** An in-page question with a text answer, in the confirmation's style: resolves with the text, or
 * null when cancelled (Esc, Cancel, a click beside it). */
export function promptDialog(message: string, opts: { value?: string; okLabel?: string; label?: string; maxLength?: number } = {}): Promise<string | null> {
  const input = h('input', { type: 'text', class: 'prompt-input', value: opts.value ?? '', maxlength: opts.maxLength ?? 200, 'data-testid': 'prompt-input', spellcheck: 'false', 'aria-label': opts.label ?? message }) as HTMLInputElement;
  const ok = h('button', { class: 'btn btn-primary', 'data-testid': 'prompt-ok', type: 'button' }, opts.okLabel ?? 'OK');
  const cancel = h('button', { class: 'btn', 'data-testid': 'prompt-cancel', type: 'button' }, 'Cancel');
  const box = h(
    'div',
    { class: 'modal', role: 'dialog', 'aria-modal': 'true', 'data-testid': 'prompt-dialog' },
    h('p', {}, message),
    h('label', { class: 'block' }, opts.label ?? '', input),
    h('div', { class: 'modal-buttons' }, cancel, ok),
  );
  return openModal<string | null>(box, ok, cancel, input, () => input.value, null);
}
