import { describe, expect, it } from 'vitest';
import type { Mission, Task } from '../src/api/models';
import {
  closeRing,
  featuresToTasks,
  haversineM,
  missionFromJson,
  nextId,
  pathLengthM,
  polygonAreaM2,
  ringSelfIntersects,
  sanitiseId,
  tasksToFeatureCollection,
  uncoveredTasks,
  usedIds,
} from '../src/lib/geo';

const square: [number, number][] = [
  [-8.705, 41.185],
  [-8.703, 41.185],
  [-8.703, 41.184],
  [-8.705, 41.184],
  [-8.705, 41.185],
];

describe('geometry', () => {
  it('measures distances', () => {
    // one minute of latitude is about 1852 m
    expect(haversineM([-8.7, 41], [-8.7, 41 + 1 / 60])).toBeGreaterThan(1850);
    expect(haversineM([-8.7, 41], [-8.7, 41 + 1 / 60])).toBeLessThan(1856);
    expect(pathLengthM([[0, 0]])).toBe(0);
  });

  it('measures a harbour-sized area', () => {
    const a = polygonAreaM2({ type: 'Polygon', coordinates: [square] });
    // 0.002° lon × 0.001° lat at 41.18°N ≈ 167.6 m × 111.2 m
    expect(a).toBeGreaterThan(18000);
    expect(a).toBeLessThan(19200);
  });

  it('closes rings and drops repeated points', () => {
    const r = closeRing([
      [1, 1],
      [1, 1],
      [2, 1],
      [2, 2],
    ]);
    expect(r).toEqual([
      [1, 1],
      [2, 1],
      [2, 2],
      [1, 1],
    ]);
  });

  it('finds self-intersections', () => {
    expect(ringSelfIntersects(square)).toBe(false);
    const bow: [number, number][] = [
      [0, 0],
      [1, 1],
      [1, 0],
      [0, 1],
      [0, 0],
    ];
    expect(ringSelfIntersects(bow)).toBe(true);
  });
});

describe('ids', () => {
  it('are unique across vehicles and tasks, case-insensitively', () => {
    const used = usedIds({ vehicles: [{ id: 'Area-1' } as never], tasks: [{ id: 'area-2' } as never] });
    expect(nextId('area', used)).toBe('area-3');
  });
  it('are sanitised', () => {
    expect(sanitiseId('  my wreck #3 ')).toBe('my-wreck-3');
    expect(sanitiseId('--x')).toBe('x');
  });
});

describe('GeoJSON tasks', () => {
  const tasks: Task[] = [
    { id: 'area-1', type: 'survey', payload: 'sidescan', area: { type: 'Polygon', coordinates: [square] } },
    { id: 'contact-1', type: 'sample', payload: 'camera', point: [-8.702, 41.1845], duration_s: 90 },
  ];

  it('round-trips through a FeatureCollection', () => {
    const fc = tasksToFeatureCollection(tasks);
    expect(fc.features).toHaveLength(2);
    expect(fc.features[0].geometry.type).toBe('Polygon');
    expect(fc.features[1].properties.duration_s).toBe(90);
    const back = featuresToTasks(JSON.parse(JSON.stringify(fc)), new Set(), 'ctd');
    expect(back.skipped).toEqual([]);
    expect(back.tasks).toEqual(tasks);
  });

  it('renames clashing ids and splits multi-geometries', () => {
    const r = featuresToTasks(
      {
        type: 'FeatureCollection',
        features: [
          { type: 'Feature', properties: { id: 'area-1' }, geometry: { type: 'Polygon', coordinates: [square] } },
          { type: 'Feature', properties: {}, geometry: { type: 'MultiPoint', coordinates: [[1, 2], [3, 4]] } },
          { type: 'Feature', properties: {}, geometry: { type: 'LineString', coordinates: [[1, 2], [3, 4]] } },
        ],
      },
      new Set(['area-1']),
      'sidescan',
    );
    expect(r.tasks.map((t) => t.id)).toEqual(['area-1-1', 'contact-1', 'contact-2']);
    expect(r.tasks[0].payload).toBe('sidescan');
    expect(r.skipped).toHaveLength(1);
  });

  it('accepts a bare geometry and closes open rings', () => {
    const r = featuresToTasks({ type: 'Polygon', coordinates: [square.slice(0, 4)] }, new Set(), 'multibeam');
    expect(r.tasks).toHaveLength(1);
    const t = r.tasks[0];
    expect(t.type === 'survey' && t.area.coordinates[0].length).toBe(5);
  });
});

describe('mission documents', () => {
  it('reads a mission or a stored mission', () => {
    const doc = {
      name: 'leixoes-phase-1',
      vehicles: [{ id: 'noptilus-1', depot: [-8.704, 41.186], speed_mps: 1, battery_wh: 700, move_w: 14, payloads: ['sidescan'] }],
      tasks: [{ id: 'area-1', type: 'survey', payload: 'sidescan', area: { type: 'Polygon', coordinates: [square] } }],
    };
    const a = missionFromJson(doc);
    expect(a.id).toBeNull();
    expect(a.mission.vehicles[0].available).toBe(true);
    expect(a.mission.settings).toEqual({ communicate_s: 60, sample_s: 60, keep_out_margin_m: 10 });
    const b = missionFromJson({ id: 'm-1', mission: doc, created_at: 'x' });
    expect(b.id).toBe('m-1');
    expect(b.mission.name).toBe('leixoes-phase-1');
    expect(() => missionFromJson({ name: 'x' })).toThrow(/vehicles/);
  });

  it('flags tasks no available vehicle can do', () => {
    const m: Mission = {
      name: 'm',
      vehicles: [
        { id: 'a', depot: [0, 0], speed_mps: 1, battery_wh: 1, move_w: 1, payloads: ['sidescan'], available: true, altimeter: true, min_depth_m: 0 },
        { id: 'b', depot: [0, 0], speed_mps: 1, battery_wh: 1, move_w: 1, payloads: ['camera'], available: false, altimeter: false, min_depth_m: 0 },
      ],
      tasks: [
        { id: 't1', type: 'survey', payload: 'sidescan', area: { type: 'Polygon', coordinates: [square] } },
        { id: 't2', type: 'sample', payload: 'camera', point: [0, 0] },
      ],
    };
    expect(uncoveredTasks(m)).toEqual(['t2']);
  });
});
