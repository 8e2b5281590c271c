import { describe, expect, it } from 'vitest';
import { fmtHms } from '../src/lib/format';
import { parsePanelState, togglePanel } from '../src/lib/panels';
import type { ReplanProposal } from '../src/api/messages';
import { fmtGain, proposalStale, proposalText } from '../src/lib/proposal';

const msg: ReplanProposal = {
  at_s: 1800.5,
  plan_id: 'p-abc',
  mission_id: 'm-def',
  makespan_s: 3600,
  predicted_end_s: 5400.5,
  current_predicted_end_s: 5800.5,
  gain_s: 400,
  message: 'a replan from 1800 s would end at 5400 s (the current plan is predicted to end at 5800 s)',
  preview: false,
  vehicles: ['auv-1'],
  assignments: [],
  left: [],
};

describe('replan proposals', () => {
  it('formats clock times as HH:MM:SS', () => {
    expect(fmtHms(0)).toBe('00:00:00');
    expect(fmtHms(5400.5)).toBe('01:30:01');
    expect(fmtHms(3599.4)).toBe('00:59:59');
    expect(fmtHms(100 * 3600)).toBe('100:00:00');
    expect(fmtHms(-61)).toBe('-00:01:01');
    expect(fmtHms(null)).toBe('—');
  });
  it('says the end alone when the server has no current prediction', () => {
    expect(proposalText({ ...msg, gain_s: null, current_predicted_end_s: null })).toBe('Replan ready: would end at 01:30:01');
  });
  it('says what the operator gains', () => {
    expect(proposalText(msg)).toBe('Replan ready: would end at 01:30:01 (current plan predicted 01:36:41, gain 7 min)');
    expect(fmtGain(0)).toBe('gain 0 min');
    expect(fmtGain(-130)).toBe('no gain: 2 min later');
    expect(fmtGain(null)).toBe('gain unknown');
  });
  it('is stale once the execution switched plan after it', () => {
    const p = msg;
    expect(proposalStale(p, { 'p-1': 0 }, 'p-1')).toBe(false);
    expect(proposalStale(p, { 'p-1': 0, 'p-2': 1900 }, 'p-2')).toBe(true);
    expect(proposalStale(p, { 'p-1': 0, 'p-2': 1000 }, 'p-2')).toBe(false);
  });
});

describe('side panels', () => {
  it('remembers which panels are collapsed', () => {
    expect(parsePanelState(null)).toEqual({ left: false, right: false });
    expect(parsePanelState('not json')).toEqual({ left: false, right: false });
    expect(parsePanelState('{"left":true,"right":"yes"}')).toEqual({ left: true, right: false });
    const s = togglePanel({ left: false, right: false }, 'right');
    expect(s).toEqual({ left: false, right: true });
    expect(togglePanel(s, 'right')).toEqual({ left: false, right: false });
    expect(togglePanel(s, 'left', false)).toEqual({ left: false, right: true });
  });
});
