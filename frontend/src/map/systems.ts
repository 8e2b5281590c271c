// Real vehicles heard on the IMC link but not in the execution watched: a marker each at the
// position of their last telemetry (GET /api/systems). Vehicles of the execution are drawn by
// VehicleLayer from the execution's own state, with their trails.
import type { SystemView } from '../api/messages';
import { store } from '../state';
import L from './leaflet';

function icon(name: string): L.DivIcon {
  return L.divIcon({
    className: 'system-marker',
    html: `<div class="sys-dot" data-testid="system-marker-${name}"></div><div class="veh-label">${name}</div>`,
    iconSize: [16, 16],
    iconAnchor: [8, 8],
  });
}

export class SystemLayer {
  private markers = new Map<string, L.Marker>();
  private group = L.layerGroup();

  constructor(map: L.Map) {
    this.group.addTo(map);
    store.events.on('systems', (s) => this.update(s));
    store.events.on('exec', () => this.update(store.systems));
  }

  /** The systems the watched real-fleet execution follows (drawn by VehicleLayer). */
  private inExecution(): Set<string> {
    const e = store.exec;
    if (!e || e.fleet !== 'imc' || e.status !== 'running') return new Set();
    return new Set(Object.keys(e.vehicles).map((v) => store.bindings[v]).filter(Boolean));
  }

  private update(systems: readonly SystemView[]): void {
    const skip = this.inExecution();
    const seen = new Set<string>();
    for (const s of systems) {
      if (!s.position || skip.has(s.name)) continue;
      seen.add(s.name);
      const ll: L.LatLngExpression = [s.position[1], s.position[0]];
      let m = this.markers.get(s.name);
      if (!m) {
        m = L.marker(ll, { icon: icon(s.name), pane: 'vehicles', keyboard: false, title: s.name });
        this.group.addLayer(m);
        this.markers.set(s.name, m);
      } else m.setLatLng(ll);
      const tip = `<b>${s.name}</b> ${s.op_mode ?? ''}<br>${s.plan ? `plan ${s.plan.state}${s.plan.plan_id ? ` ${s.plan.plan_id}` : ''}` : 'no plan'}${s.depth_m != null ? ` · depth ${s.depth_m.toFixed(1)} m` : ''}`;
      if (m.getTooltip()) m.setTooltipContent(tip);
      else m.bindTooltip(tip, { direction: 'right', offset: [10, 0] });
    }
    for (const [name, m] of this.markers) {
      if (seen.has(name)) continue;
      this.group.removeLayer(m);
      this.markers.delete(name);
    }
  }
}
