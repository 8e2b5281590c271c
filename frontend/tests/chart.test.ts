// The chart in the console: depth colours and labels, keep-out ids and imports, depth file formats,
// and the store marking the shown plan stale when the mission it was made for changes (a keep-out
// area added, edited or deleted, a task moved), fresh again when undone.
import { describe, expect, it, vi } from 'vitest';
import type { KeepOutArea, Mission, PlanDocument } from '../src/api/models';
import {
  bandColor,
  bandLabel,
  chartKey,
  depthColor,
  depthFormatOf,
  depthProbeMission,
  depthWords,
  mergeKeepOut,
  nextKeepOutId,
  planChanges,
  planningKey,
  warningsFor,
} from '../src/lib/chart';
import { defaultMission, missionFromJson } from '../src/lib/geo';
import { store } from '../src/state';

// the store's undo says what it undid in a toast: no page here
vi.mock('../src/ui', () => ({ toast: () => undefined }));

const square = (x: number, y: number, d = 0.001): KeepOutArea['area'] => ({
  type: 'Polygon',
  coordinates: [[[x, y], [x + d, y], [x + d, y + d], [x, y + d], [x, y]]],
});

function mission(): Mission {
  const m = defaultMission();
  m.tasks = [{ id: 'contact-1', type: 'sample', payload: 'camera', point: [-8.701, 41.184] }];
  return m;
}

describe('depth colours and words', () => {
  it('shades shallow water darker, as a nautical chart does', () => {
    const lum = (c: string) => parseInt(c.slice(1, 3), 16) + parseInt(c.slice(3, 5), 16) + parseInt(c.slice(5, 7), 16);
    expect(lum(depthColor(1))).toBeLessThan(lum(depthColor(5)));
    expect(lum(depthColor(5))).toBeLessThan(lum(depthColor(20)));
    expect(depthColor(-1)).not.toBe(depthColor(0));
    expect(bandColor({ from_m: 2, to_m: 4 })).toBe(depthColor(3));
    expect(depthColor(1000)).toMatch(/^#[0-9a-f]{6}$/);
  });

  it('labels bands and the pointer read-out', () => {
    expect(bandLabel({ from_m: 0, to_m: 2 })).toBe('0–2 m');
    expect(bandLabel({ from_m: 10, to_m: 15.5 })).toBe('10–15.5 m');
    expect(bandLabel({ from_m: -2, to_m: 0 })).toBe('dries 2–0 m');
    expect(depthWords(4.26)).toBe('depth 4.3 m');
    expect(depthWords(null)).toBe('depth unknown');
    expect(depthWords(-0.5)).toBe('dries 0.5 m');
  });
});

describe('keep-out areas and depth files', () => {
  it('gives new areas free ids and renames imported ones that clash', () => {
    const m = mission();
    expect(nextKeepOutId(m)).toBe('keep-out-1');
    m.keep_out = [{ id: 'keep-out-1', reason: '', area: square(-8.7, 41.18) }, { id: 'Pier', reason: 'pier', area: square(-8.69, 41.18) }];
    expect(nextKeepOutId(m)).toBe('keep-out-2');
    const merged = mergeKeepOut(m.keep_out, [{ id: 'pier', reason: 'the other pier', area: square(-8.68, 41.18) }, { id: 'lane', reason: 'lane', area: square(-8.67, 41.18) }]);
    expect(merged.map((z) => z.id)).toEqual(['keep-out-1', 'Pier', 'pier-1', 'lane']);
    expect(mergeKeepOut(undefined, merged).length).toBe(4);
  });

  it('knows a depth file by its name', () => {
    expect(depthFormatOf('bathymetry-apdl.ini')).toBe('dune');
    expect(depthFormatOf('soundings.XYZ')).toBe('xyz');
    expect(depthFormatOf('survey.csv')).toBe('xyz');
    expect(depthFormatOf('gebco.tif')).toBe('grid');
    expect(depthFormatOf('chart.pmtiles')).toBeNull();
  });

  it('reads a mission file with its chart', () => {
    const doc = {
      name: 'charted',
      vehicles: [{ id: 'a', depot: [-8.704, 41.186], speed_mps: 1, battery_wh: 700, payloads: ['camera'], min_depth_m: 2.5 }],
      tasks: [],
      keep_out: [{ id: 'pier', reason: 'pier', area: square(-8.7, 41.18) }],
      depth: { soundings: [[-8.7, 41.18, 3], [-8.69, 41.18, 4], [-8.7, 41.19, 5]], source: 'test' },
      settings: { keep_out_margin_m: 25 },
    };
    const { mission: m } = missionFromJson(doc);
    expect(m.vehicles[0].min_depth_m).toBe(2.5);
    expect(m.keep_out?.[0].id).toBe('pier');
    expect(m.depth?.soundings?.length).toBe(3);
    expect(m.settings?.keep_out_margin_m).toBe(25);
    const probe = depthProbeMission(m);
    expect(probe.tasks).toEqual([]);
    expect(probe.depth).toBe(m.depth);
  });

  it('finds the warnings about a task or a vehicle', () => {
    const chart = {
      known: false, hull: null, bands: [], min_m: null, max_m: null, source: null, soundings: 0,
      warnings: [
        { kind: 'keep_out' as const, task: 'contact-1', vehicle: null, area: 'pier', at: null, message: 'in the pier' },
        { kind: 'shallow' as const, task: null, vehicle: 'noptilus-1', area: null, at: null, message: 'too shallow' },
      ],
    };
    expect(warningsFor(chart, 'contact-1').map((w) => w.message)).toEqual(['in the pier']);
    expect(warningsFor(chart, 'noptilus-1').map((w) => w.message)).toEqual(['too shallow']);
    expect(warningsFor(null, 'x')).toEqual([]);
  });
});

describe('what a plan depends on', () => {
  it('is the same for a mission with its defaults filled or left out, and not its name', () => {
    const a = mission();
    const b = JSON.parse(JSON.stringify(a)) as Mission;
    b.name = 'renamed';
    for (const v of b.vehicles) delete (v as Partial<typeof v>).min_depth_m;
    b.settings = { communicate_s: 60, sample_s: 60, keep_out_margin_m: 10 };
    b.keep_out = [];
    expect(planningKey(b)).toBe(planningKey(a));
    expect(chartKey(b)).not.toBe(chartKey({ ...a, keep_out: [{ id: 'x', reason: '', area: square(0, 0) }] }));
  });

  it('says what changed', () => {
    const a = mission();
    const b = JSON.parse(JSON.stringify(a)) as Mission;
    b.keep_out = [{ id: 'keep-out-1', reason: 'divers', area: square(-8.7, 41.18) }];
    expect(planChanges(a, b)).toEqual(['keep-out area keep-out-1 added']);
    expect(planChanges(b, a)).toEqual(['keep-out area keep-out-1 deleted']);
    const c = JSON.parse(JSON.stringify(b)) as Mission;
    c.keep_out![0].area = square(-8.7, 41.18, 0.002);
    c.vehicles[0].min_depth_m = 3;
    expect(planChanges(b, c)).toEqual(['keep-out area keep-out-1 changed', 'the fleet changed']);
    // a reason is words for the operator, not something a plan depends on
    const d = JSON.parse(JSON.stringify(b)) as Mission;
    d.keep_out![0].reason = 'swimmers';
    expect(planningKey(d)).toBe(planningKey(b));
  });
});

describe('the store marks the shown plan stale', () => {
  const plan = (missionId: string): PlanDocument =>
    ({ id: 'p-1', mission_id: missionId, status: 'solved', engine: 'fleet', steps: [], locations: {}, solve_time_s: 1, makespan_s: 100 }) as unknown as PlanDocument;

  it('when a keep-out area is added, edited or deleted, and fresh again on undo', () => {
    store.setRole('operator', true);
    const m = mission();
    store.setMission(m, 'm-1', { saved: true, label: 'load' });
    const seen: boolean[] = [];
    const off = store.events.on('planStale', (s) => seen.push(s));
    store.setPlan(plan('m-1'), JSON.parse(JSON.stringify(store.mission)) as Mission);
    expect(store.planStale).toBe(false);

    store.editMission('add keep-out area keep-out-1', (mm) => (mm.keep_out = [{ id: 'keep-out-1', reason: 'divers', area: square(-8.7, 41.18) }]));
    expect(store.planStale).toBe(true);
    expect(store.planChanges()).toEqual(['keep-out area keep-out-1 added']);
    store.undoEdit();
    expect(store.planStale).toBe(false);
    store.redoEdit();
    expect(store.planStale).toBe(true);

    // planned again with the area: fresh; then the area is edited, then deleted
    store.setPlan(plan('m-1'), JSON.parse(JSON.stringify(store.mission)) as Mission);
    expect(store.planStale).toBe(false);
    store.editMission('edit keep-out area keep-out-1', (mm) => (mm.keep_out![0].area = square(-8.7, 41.18, 0.003)));
    expect(store.planChanges()).toEqual(['keep-out area keep-out-1 changed']);
    store.undoEdit();
    store.editMission('delete keep-out area keep-out-1', (mm) => (mm.keep_out = []));
    expect(store.planChanges()).toEqual(['keep-out area keep-out-1 deleted']);
    // a task moved makes it stale as well
    store.undoEdit();
    expect(store.planStale).toBe(false);
    store.editMission('move contact-1', (mm) => {
      const t = mm.tasks[0];
      if (t.type === 'sample') t.point = [-8.702, 41.184];
    });
    expect(store.planChanges()).toEqual(['the tasks changed']);
    expect(seen).toEqual([true, false, true, false, true, false, true, false, true]);
    off();
  });

  it('not for a plan of another mission', () => {
    store.setMission(mission(), 'm-2', { saved: true, label: 'load' });
    store.setPlan(plan('m-other'), mission());
    store.editMission('add keep-out area', (mm) => (mm.keep_out = [{ id: 'k', reason: '', area: square(-8.7, 41.18) }]));
    expect(store.planStale).toBe(false);
    store.setPlan(null, null);
  });

  it('shares the depth between undo steps instead of copying it', () => {
    const m = mission();
    m.depth = { soundings: [[-8.7, 41.18, 3], [-8.69, 41.18, 4], [-8.7, 41.19, 5]], source: 's' };
    store.setMission(m, 'm-3', { saved: true, label: 'load' });
    const depth = store.mission.depth;
    store.editMission('rename', (mm) => (mm.name = 'other'));
    expect(store.mission.depth).toBe(depth);
    store.undoEdit();
    expect(store.mission.depth).toBe(depth);
    store.editMission('remove the depth', (mm) => delete mm.depth);
    expect(store.mission.depth).toBeUndefined();
    store.undoEdit();
    expect(store.mission.depth).toBe(depth);
  });
});
