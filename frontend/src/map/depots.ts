// Vehicle depots on the map: draggable markers (operator), and a "place depot" click mode.
import type { LonLat } from '../api/models';
import { vehicleColor } from '../lib/colors';
import { roundLonLat } from '../lib/geo';
import { store } from '../state';
import { toast } from '../ui';
import L from './leaflet';

function depotIcon(id: string, color: string, warned = false): L.DivIcon {
  return L.divIcon({
    className: `depot-marker${warned ? ' warned' : ''}`,
    html: `<div class="depot-box" data-testid="depot-marker-${id}" style="background:${color}">D</div><div class="depot-label">${id}</div>`,
    iconSize: [24, 24],
    iconAnchor: [12, 12],
  });
}

export class DepotLayer {
  private markers = new Map<string, L.Marker>();
  private placing: string | null = null;

  constructor(private readonly map: L.Map) {
    store.events.on('mission', () => this.sync());
    store.events.on('role', () => this.sync());
    // a depot or start the chart warns about (in a keep-out area, too shallow) is outlined
    store.events.on('chart', () => this.sync());
    map.on('click', (e: L.LeafletMouseEvent) => {
      if (!this.placing) return;
      const id = this.placing;
      this.stopPlacing();
      const p = roundLonLat([e.latlng.lng, e.latlng.lat]);
      store.editMission(`place depot of ${id}`, (m) => {
        const v = m.vehicles.find((x) => x.id === id);
        if (v) {
          const wasAtDepot = !v.position || (v.position[0] === v.depot[0] && v.position[1] === v.depot[1]);
          v.depot = p;
          if (wasAtDepot) delete v.position;
        }
      });
    });
    this.sync();
  }

  startPlacing(id: string): void {
    if (store.readOnly) return;
    this.placing = id;
    this.map.getContainer().classList.add('placing-depot');
    toast(`Click on the map where ${id}'s depot is. Esc cancels.`, 'info', 3000);
  }

  stopPlacing(): void {
    this.placing = null;
    this.map.getContainer().classList.remove('placing-depot');
  }

  get isPlacing(): boolean {
    return this.placing !== null;
  }

  private sync(): void {
    const order = store.mission.vehicles.map((v) => v.id);
    const seen = new Set<string>();
    const warned = new Set((store.chart?.warnings ?? []).filter((w) => w.vehicle && !w.task).map((w) => w.vehicle));
    for (const v of store.mission.vehicles) {
      seen.add(v.id);
      const color = vehicleColor(v.id, order);
      let mk = this.markers.get(v.id);
      const ll = L.latLng(v.depot[1], v.depot[0]);
      if (!mk) {
        const id = v.id;
        mk = L.marker(ll, { icon: depotIcon(v.id, color, warned.has(v.id)), pane: 'depots', draggable: !store.readOnly, keyboard: false, autoPan: true, title: `${v.id} depot` });
        mk.on('dragend', () => {
          const p = mk!.getLatLng();
          const pos: LonLat = roundLonLat([p.lng, p.lat]);
          store.editMission(`move depot of ${id}`, (m) => {
            const veh = m.vehicles.find((x) => x.id === id);
            if (veh) {
              const wasAtDepot = !veh.position || (veh.position[0] === veh.depot[0] && veh.position[1] === veh.depot[1]);
              veh.depot = pos;
              if (wasAtDepot) delete veh.position;
            }
          });
        });
        (mk as L.Marker & { _iconKey?: string })._iconKey = `${color}|${warned.has(v.id)}`;
        mk.addTo(this.map);
        this.markers.set(v.id, mk);
      } else {
        if (!mk.getLatLng().equals(ll)) mk.setLatLng(ll);
        // a new icon only when it looks different (a depot being dragged keeps its element)
        const key = `${color}|${warned.has(v.id)}`;
        const m = mk as L.Marker & { _iconKey?: string };
        if (m._iconKey !== key) {
          m._iconKey = key;
          mk.setIcon(depotIcon(v.id, color, warned.has(v.id)));
        }
      }
      if (store.readOnly) mk.dragging?.disable();
      else mk.dragging?.enable();
      mk.setOpacity(v.available === false ? 0.45 : 1);
    }
    for (const [id, mk] of this.markers) {
      if (!seen.has(id)) {
        mk.remove();
        this.markers.delete(id);
      }
    }
  }
}
