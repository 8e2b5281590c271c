// Vehicles during execution: a marker per vehicle rotated to its heading, and its trail.
import type { LonLat, VehicleState } from '../api/models';
import { vehicleColor } from '../lib/colors';
import { haversineM } from '../lib/geo';
import { store } from '../state';
import L from './leaflet';

function bearingDeg(a: LonLat, b: LonLat): number {
  const toRad = Math.PI / 180;
  const y = Math.sin((b[0] - a[0]) * toRad) * Math.cos(b[1] * toRad);
  const x = Math.cos(a[1] * toRad) * Math.sin(b[1] * toRad) - Math.sin(a[1] * toRad) * Math.cos(b[1] * toRad) * Math.cos((b[0] - a[0]) * toRad);
  return ((Math.atan2(y, x) / toRad) + 360) % 360;
}

interface Tracked {
  marker: L.Marker;
  trail: L.Polyline;
  last: LonLat;
  heading: number;
}

function icon(id: string, color: string): L.DivIcon {
  return L.divIcon({
    className: 'vehicle-marker',
    html:
      `<div class="veh-rot" data-testid="vehicle-marker-${id}" data-vehicle="${id}">` +
      `<svg viewBox="-16 -16 32 32" width="34" height="34" aria-hidden="true"><path d="M0,-14 L9,11 L0,6 L-9,11 Z" fill="${color}" stroke="#000" stroke-width="2.2" stroke-linejoin="round"/></svg>` +
      `</div><div class="veh-label" style="border-color:${color}">${id}</div>`,
    iconSize: [34, 34],
    iconAnchor: [17, 17],
  });
}

export class VehicleLayer {
  private tracked = new Map<string, Tracked>();
  private group = L.layerGroup();
  trails = true;

  constructor(private readonly map: L.Map) {
    this.group.addTo(map);
    store.events.on('execTick', (e) => this.update(e.vehicles));
    store.events.on('exec', (e) => {
      if (!e) this.clear();
    });
  }

  clear(): void {
    this.group.clearLayers();
    this.tracked.clear();
  }

  private update(vehicles: Record<string, VehicleState>): void {
    const order = (store.planMission ?? store.mission).vehicles.map((v) => v.id);
    for (const [id, st] of Object.entries(vehicles)) {
      if (!st?.position) continue;
      const pos: LonLat = [st.position[0], st.position[1]];
      let t = this.tracked.get(id);
      const color = vehicleColor(id, order);
      if (!t) {
        const marker = L.marker([pos[1], pos[0]], { icon: icon(id, color), pane: 'vehicles', keyboard: false, interactive: true, title: id });
        const trail = L.polyline([[pos[1], pos[0]]], { pane: 'routesTop', color, weight: 3, opacity: 0.85, className: 'vehicle-trail', interactive: false });
        this.group.addLayer(trail);
        this.group.addLayer(marker);
        t = { marker, trail, last: pos, heading: st.heading_deg ?? 0 };
        this.tracked.set(id, t);
      }
      const moved = haversineM(t.last, pos);
      if (st.heading_deg != null && Number.isFinite(st.heading_deg)) t.heading = st.heading_deg;
      else if (moved > 0.5) t.heading = bearingDeg(t.last, pos);
      if (moved > 1) {
        t.trail.addLatLng([pos[1], pos[0]]);
        const n = t.trail.getLatLngs().length;
        if (n > 3000) t.trail.setLatLngs((t.trail.getLatLngs() as L.LatLng[]).slice(n - 2500));
        t.last = pos;
      }
      t.marker.setLatLng([pos[1], pos[0]]);
      const el = t.marker.getElement()?.querySelector('.veh-rot') as HTMLElement | null;
      if (el) {
        el.style.transform = `rotate(${t.heading}deg)`;
        el.dataset.heading = t.heading.toFixed(0);
        el.dataset.action = st.action ?? '';
      }
      const tip = `<b>${id}</b> ${st.action ?? 'idle'}${st.task ? ` ${st.task}` : ''}<br>battery ${st.battery_wh != null ? st.battery_wh.toFixed(1) : '—'} Wh · depth ${st.depth_m != null ? st.depth_m.toFixed(1) : '—'} m · heading ${t.heading.toFixed(0)}°`;
      if (t.marker.getTooltip()) t.marker.setTooltipContent(tip);
      else t.marker.bindTooltip(tip, { direction: 'right', offset: [14, 0] });
    }
  }

  setTrails(v: boolean): void {
    this.trails = v;
    for (const t of this.tracked.values()) t.trail.setStyle({ opacity: v ? 0.85 : 0 });
  }

  fit(): void {
    const b = L.latLngBounds([]);
    for (const t of this.tracked.values()) b.extend(t.marker.getLatLng());
    if (b.isValid()) this.map.fitBounds(b.pad(0.3), { maxZoom: 17 });
  }
}
