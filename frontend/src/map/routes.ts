// Plan routes on the map: per vehicle colour, move paths dashed, survey paths solid, sample and
// communicate as rings; the compared plan drawn thinner and lighter underneath.
import type { LonLat, PlanDocument, PlanStep } from '../api/models';
import { vehicleColor } from '../lib/colors';
import { escapeHtml, fmtClock, fmtDuration, fmtEnergy } from '../lib/format';
import { store } from '../state';
import L from './leaflet';

function stepPath(plan: PlanDocument, s: PlanStep): LonLat[] {
  if (s.path && s.path.length > 1) return s.path;
  const a = plan.locations[s.from];
  const b = plan.locations[s.to];
  if (a && b) return a[0] === b[0] && a[1] === b[1] ? [a] : [a, b];
  return a ? [a] : b ? [b] : [];
}

function tip(s: PlanStep, label: string): string {
  return `<b>${escapeHtml(s.vehicle)}</b> ${escapeHtml(s.action)}${s.task ? ` <b>${escapeHtml(s.task)}</b>` : ''}${label}<br>start ${fmtClock(s.start_s)} · ${fmtDuration(s.duration_s)} · ${fmtEnergy(s.energy_wh)}`;
}

function tipMany(steps: PlanStep[], label: string): string {
  const s = steps[0];
  const tasks = steps.map((x) => x.task ?? '?');
  return `<b>${escapeHtml(s.vehicle)}</b> ${escapeHtml(s.action)} ×${steps.length}${label}<br>for ${escapeHtml(tasks.slice(0, 6).join(', '))}${tasks.length > 6 ? ', …' : ''}<br>from ${fmtClock(s.start_s)}`;
}

// Above this many steps a plan's routes go on a canvas: one SVG element per step (thousands on a
// plan of 500+ tasks) made showing the plan and every pan or zoom slow. Smaller plans keep SVG
// paths, with their classes (route-move, route-survey, route-compare) for styling and the tests.
export const CANVAS_STEPS = 400;

export class RouteLayer {
  private primary = L.layerGroup();
  private compare = L.layerGroup();
  private canvas: Record<'routes' | 'routesTop', L.Canvas>;
  visible = true;

  constructor(private readonly map: L.Map) {
    this.canvas = { routes: L.canvas({ pane: 'routes', padding: 0.3 }), routesTop: L.canvas({ pane: 'routesTop', padding: 0.3 }) };
    this.primary.addTo(map);
    this.compare.addTo(map);
    store.events.on('plan', () => this.draw());
    store.events.on('compare', () => this.draw());
    // a stale plan's routes are drawn faded: the mission they were made for changed
    store.events.on('planStale', (s) => {
      map.getContainer().dataset.planStale = String(s);
    });
  }

  private drawPlan(group: L.LayerGroup, plan: PlanDocument, faint: boolean): void {
    group.clearLayers();
    if (plan.status !== 'solved') return;
    const order = (store.planMission ?? store.mission).vehicles.map((v) => v.id);
    const pane = faint ? 'routes' : 'routesTop';
    const label = faint ? ` <i>(compared: ${escapeHtml(plan.engine)})</i>` : '';
    const large = plan.steps.length > CANVAS_STEPS;
    const renderer = large ? { renderer: this.canvas[pane] } : {};
    // a large plan draws one ring where a vehicle does the same thing at the same place again (its
    // communicate steps at the depot, one a task: a thousand rings on one spot for t1000v30)
    const rings = new Map<string, PlanStep[]>();
    for (const s of plan.steps) {
      const color = vehicleColor(s.vehicle, order);
      const pts = stepPath(plan, s).map((p) => [p[1], p[0]] as L.LatLngTuple);
      if (!pts.length) continue;
      const ring = !((s.action === 'move' || s.action === 'survey') && pts.length > 1);
      // the steps this ring stands for (filled as the loop goes on)
      let again: PlanStep[] | undefined;
      if (large && ring) {
        const key = `${s.vehicle}|${s.action}|${pts[0][0]},${pts[0][1]}`;
        const same = rings.get(key);
        if (same) {
          same.push(s);
          continue;
        }
        again = [s];
        rings.set(key, again);
      }
      let layer: L.Layer;
      if ((s.action === 'move' || s.action === 'survey') && pts.length > 1) {
        const survey = s.action === 'survey';
        layer = L.polyline(pts, {
          pane,
          ...renderer,
          color,
          weight: faint ? 2.5 : survey ? 4 : 3.5,
          opacity: faint ? 0.5 : 0.95,
          dashArray: survey ? undefined : faint ? '4 6' : '10 8',
          lineCap: 'round',
          className: `route route-${s.action} route-${faint ? 'compare' : 'primary'}`,
        });
      } else {
        layer = L.circleMarker(pts[0], {
          pane,
          ...renderer,
          radius: s.action === 'sample' ? (faint ? 7 : 10) : faint ? 5 : 7,
          color,
          weight: faint ? 2 : 3,
          fillColor: s.action === 'sample' ? '#ffffff' : color,
          fillOpacity: s.action === 'sample' ? 0.9 : 0.5,
          opacity: faint ? 0.6 : 1,
          className: `route route-${s.action}`,
        });
      }
      layer.bindTooltip(() => (again && again.length > 1 ? tipMany(again, label) : tip(s, label)), { sticky: true, className: 'route-tooltip' }); // built when shown
      if (s.task) {
        const task = s.task;
        layer.on('click', () => store.select(task));
      }
      group.addLayer(layer);
    }
  }

  draw(): void {
    if (store.plan) this.drawPlan(this.primary, store.plan, false);
    else this.primary.clearLayers();
    if (store.comparePlan && store.comparePlan.id !== store.plan?.id) this.drawPlan(this.compare, store.comparePlan, true);
    else this.compare.clearLayers();
    // a mark for the e2e tests and bench/console_draw.py: which plan the routes show, and how many shapes
    const el = this.map.getContainer();
    el.dataset.routesPlan = store.plan?.status === 'solved' ? store.plan.id : '';
    el.dataset.routeShapes = String(this.primary.getLayers().length);
    el.dataset.routeRenderer = (store.plan?.steps.length ?? 0) > CANVAS_STEPS ? 'canvas' : 'svg';
  }

  setVisible(v: boolean): void {
    this.visible = v;
    for (const g of [this.primary, this.compare]) {
      if (v) g.addTo(this.map);
      else g.remove();
    }
  }

  fit(): void {
    const b = L.latLngBounds([]);
    this.primary.eachLayer((l) => {
      if (l instanceof L.Polyline) b.extend(l.getBounds());
      else if (l instanceof L.CircleMarker) b.extend(l.getLatLng());
    });
    if (b.isValid()) this.map.fitBounds(b, { padding: [40, 40], maxZoom: 17 });
  }
}
