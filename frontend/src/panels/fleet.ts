// Fleet panel: vehicles with payloads, battery, speed, move power, depot, availability.
import type { LonLat } from '../api/models';
import { warningsFor } from '../lib/chart';
import { vehicleColor } from '../lib/colors';
import { ID_RE, defaultVehicle, nextId, usedIds } from '../lib/geo';
import { store } from '../state';
import { clear, h, numberInput, section, setOperatorControls, toast } from '../ui';

export interface FleetDeps {
  mapCenter: () => LonLat;
  placeDepot: (vehicleId: string) => void;
  centreOn: (p: LonLat) => void;
}

export function initFleetPanel(host: HTMLElement, deps: FleetDeps): void {
  const list = h('div', { class: 'vehicle-list', 'data-testid': 'vehicle-list' });
  const addBtn = h('button', { class: 'btn op', 'data-testid': 'add-vehicle', type: 'button' }, '+ Add vehicle');
  const summary = h('p', { class: 'muted', 'data-testid': 'fleet-summary' });
  host.append(section('fleet', 'Fleet', summary, list, addBtn));

  addBtn.addEventListener('click', () => {
    const used = usedIds(store.mission);
    const id = nextId('auv', used);
    const first = store.mission.vehicles[0];
    const at = first ? first.depot : deps.mapCenter();
    store.editMission(`add vehicle ${id}`, (m) => {
      const v = defaultVehicle(id, [at[0] + 0.0004 * m.vehicles.length, at[1]]);
      m.vehicles.push(v);
    });
  });

  // each vehicle's badge for the chart's warnings (a depot in a keep-out area, too shallow water):
  // filled when the chart's answer comes, without building the cards again
  const badges = new Map<string, HTMLElement>();
  const fillBadge = (id: string) => {
    const el = badges.get(id);
    if (!el) return;
    const ws = warningsFor(store.chart, id).filter((w) => !w.task);
    el.hidden = !ws.length;
    el.textContent = ws.map((w) => `⚠ ${w.message}`).join('\n');
  };
  store.events.on('chart', () => {
    for (const id of badges.keys()) fillBadge(id);
  });

  let lastKey = '';
  const render = (force = false) => {
    const cat = store.fullCatalogue();
    const key = JSON.stringify([store.mission.vehicles, Object.keys(cat), store.role]);
    if (!force && key === lastKey) return;
    lastKey = key;
    clear(list);
    badges.clear();
    const order = store.mission.vehicles.map((v) => v.id);
    const payloadNames = Object.keys(cat);
    for (const v of store.mission.vehicles) {
      for (const p of v.payloads) if (!payloadNames.includes(p)) payloadNames.push(p);
    }
    const available = store.mission.vehicles.filter((v) => v.available !== false).length;
    summary.textContent = `${store.mission.vehicles.length} vehicle(s), ${available} available.`;

    for (const v of store.mission.vehicles) {
      const id = v.id;
      const edit = (label: string, fn: (veh: (typeof store.mission.vehicles)[number]) => void) =>
        store.editMission(label, (m) => {
          const veh = m.vehicles.find((x) => x.id === id);
          if (veh) fn(veh);
        });

      const idInput = h('input', { class: 'op vehicle-id', value: v.id, 'data-testid': `vehicle-id-${id}`, 'aria-label': 'Vehicle id', spellcheck: 'false' }) as HTMLInputElement;
      idInput.addEventListener('change', () => {
        const nid = idInput.value.trim();
        if (nid === id) return;
        const used = usedIds(store.mission);
        used.delete(id.toLowerCase());
        if (!ID_RE.test(nid) || nid.length > 64) {
          toast('A vehicle id is letters, digits, "_", "." or "-", starting with a letter or digit.', 'warn');
          idInput.value = id;
          return;
        }
        if (used.has(nid.toLowerCase())) {
          toast(`The id "${nid}" is already used by a vehicle or task.`, 'warn');
          idInput.value = id;
          return;
        }
        edit(`rename ${id} to ${nid}`, (veh) => {
          veh.id = nid;
        });
      });

      const avail = h('input', { type: 'checkbox', class: 'op', checked: v.available !== false, 'data-testid': `vehicle-available-${id}`, id: `avail-${id}` }) as HTMLInputElement;
      avail.addEventListener('change', () => edit(`${avail.checked ? 'enable' : 'disable'} ${id}`, (veh) => (veh.available = avail.checked)));

      const remove = h('button', { class: 'btn btn-small btn-danger op', type: 'button', 'data-testid': `vehicle-remove-${id}`, title: `Remove ${id}` }, '✕');
      remove.addEventListener('click', () => {
        if (store.mission.vehicles.length <= 1) {
          toast('The fleet needs at least one vehicle.', 'warn');
          return;
        }
        store.editMission(`remove vehicle ${id}`, (m) => {
          m.vehicles = m.vehicles.filter((x) => x.id !== id);
        });
      });

      const payloads = h(
        'div',
        { class: 'payload-checks', 'data-testid': `vehicle-payloads-${id}` },
        payloadNames.map((p) => {
          const cb = h('input', { type: 'checkbox', class: 'op', checked: v.payloads.includes(p), 'data-testid': `vehicle-payload-${id}-${p}` }) as HTMLInputElement;
          cb.addEventListener('change', () =>
            edit(`${cb.checked ? 'fit' : 'remove'} ${p} on ${id}`, (veh) => {
              veh.payloads = cb.checked ? [...new Set([...veh.payloads, p])] : veh.payloads.filter((x) => x !== p);
            }),
          );
          return h('label', { class: 'chip', title: cat[p] ? `${cat[p].power_w} W, swath ${cat[p].swath_m} m` : 'not in the catalogue' }, cb, p);
        }),
      );

      const battery = numberInput({ class: 'op', min: 0, step: 10, value: v.battery_wh, 'data-testid': `vehicle-battery-${id}` }, (x) => edit(`battery of ${id}`, (veh) => (veh.battery_wh = x)));
      const speed = numberInput({ class: 'op', min: 0.1, max: 10, step: 0.1, value: v.speed_mps, 'data-testid': `vehicle-speed-${id}` }, (x) => edit(`speed of ${id}`, (veh) => (veh.speed_mps = x)));
      const movew = numberInput({ class: 'op', min: 0, step: 1, value: v.move_w, 'data-testid': `vehicle-movew-${id}` }, (x) => edit(`move power of ${id}`, (veh) => (veh.move_w = x)));
      const minDepth = numberInput({ class: 'op', min: 0, max: 1000, step: 0.5, value: v.min_depth_m ?? 0, 'data-testid': `vehicle-mindepth-${id}`, title: 'The least water this vehicle may move or survey in (0: no limit)' }, (x) =>
        edit(`least depth of ${id}`, (veh) => (veh.min_depth_m = Math.max(0, Math.min(1000, x)))),
      );
      const badge = h('div', { class: 'flag flag-warn chart-warn', 'data-testid': `vehicle-chart-warning-${id}`, hidden: true });
      badges.set(id, badge);

      const place = h('button', { class: 'btn btn-small op', type: 'button', 'data-testid': `vehicle-place-depot-${id}`, title: 'Click on the map to set the depot' }, 'Place depot');
      place.addEventListener('click', () => deps.placeDepot(id));
      const goto = h('button', { class: 'btn btn-small', type: 'button', title: 'Show on the map' }, '◎');
      goto.addEventListener('click', () => deps.centreOn(v.position ?? v.depot));

      const pos = v.position && (v.position[0] !== v.depot[0] || v.position[1] !== v.depot[1]);
      const resetPos = h('button', { class: 'btn btn-small op', type: 'button', 'data-testid': `vehicle-reset-position-${id}` }, 'start at depot');
      resetPos.addEventListener('click', () => edit(`${id} starts at its depot`, (veh) => delete veh.position));

      const card = h(
        'div',
        { class: `vehicle-card${v.available === false ? ' unavailable' : ''}`, 'data-testid': `vehicle-${id}` },
        h('div', { class: 'vehicle-head' }, h('span', { class: 'swatch', style: `background:${vehicleColor(id, order)}` }), idInput, h('label', { class: 'toggle', for: `avail-${id}` }, avail, 'available'), remove),
        payloads,
        h(
          'div',
          { class: 'vehicle-grid' },
          h('label', {}, 'Battery, Wh', battery),
          h('label', {}, 'Speed, m/s', speed),
          h('label', {}, 'Move power, W', movew),
          h('label', {}, 'Min depth, m', minDepth),
        ),
        badge,
        h('div', { class: 'vehicle-depot' }, h('span', { 'data-testid': `vehicle-depot-${id}` }, `Depot ${v.depot[1].toFixed(5)}, ${v.depot[0].toFixed(5)}`), place, goto),
        pos ? h('div', { class: 'vehicle-depot muted' }, `Now at ${v.position![1].toFixed(5)}, ${v.position![0].toFixed(5)}`, resetPos) : null,
      );
      list.append(card);
    }
    for (const id of badges.keys()) fillBadge(id);
    setOperatorControls(host, !store.readOnly);
  };
  store.events.on('mission', () => render());
  store.events.on('catalogue', () => render(true));
  store.events.on('role', () => render(true));
  render(true);
}
