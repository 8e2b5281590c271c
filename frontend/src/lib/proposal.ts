// Replan proposals (attached by the server to drift alerts): their wording, and whether one is
// still worth showing.
import type { ReplanProposal } from '../api/messages';
import { fmtHms } from './format';

/** "gain 6 min", or "no gain: 2 min later" when the proposal ends after the current prediction. */
export function fmtGain(gainS: number | null): string {
  if (gainS === null || !Number.isFinite(gainS)) return 'gain unknown';
  const min = Math.round(gainS / 60);
  if (gainS >= 0) return `gain ${min} min`;
  return `no gain: ${Math.abs(min)} min later`;
}

/** The operator's line: "Replan ready: would end at 01:40:00 (current plan predicted 01:46:00, gain 6 min)". */
export function proposalText(p: ReplanProposal): string {
  const cur = p.current_predicted_end_s;
  return `Replan ready: would end at ${fmtHms(p.predicted_end_s)}${cur !== null ? ` (current plan predicted ${fmtHms(cur)}, ${fmtGain(p.gain_s)})` : ''}`;
}

/** A proposal made before the execution last switched plan (a replan since) no longer applies. */
export function proposalStale(p: ReplanProposal, planStarts: Record<string, number>, currentPlanId: string): boolean {
  const since = planStarts[currentPlanId];
  return since !== undefined && since > p.at_s + 1e-6;
}
