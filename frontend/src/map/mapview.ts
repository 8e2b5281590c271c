// The map: plain sea-coloured background, no tile layer, panes for each kind of layer.
import L from './geoman';
import { fmtLatLon } from '../lib/format';
import { h } from '../ui';

export const HOME: L.LatLngExpression = [41.1845, -8.7005];
export const HOME_ZOOM = 15;

export function createMap(container: HTMLElement): L.Map {
  const map = L.map(container, {
    center: HOME,
    zoom: HOME_ZOOM,
    minZoom: 3,
    maxZoom: 20,
    zoomSnap: 0.5,
    zoomDelta: 0.5,
    wheelPxPerZoomLevel: 90,
    attributionControl: true,
    zoomControl: false,
    preferCanvas: false,
    worldCopyJump: false,
    boxZoom: true,
    keyboard: true,
    // geoman is opt-in (see geoman.ts): the map itself must opt in
    pmIgnore: false,
  });
  map.attributionControl.setPrefix(false);
  map.attributionControl.addAttribution('Land: Natural Earth via world-atlas · Leixões outline: hand-drawn, not for navigation');

  const panes: [string, number][] = [
    ['basemap', 200],
    ['detail', 210],
    ['depth', 215],
    ['chartTiles', 220],
    ['charts', 250],
    ['keepout', 300],
    ['labels', 260],
    ['coverage', 350],
    ['routes', 380],
    ['routesTop', 390],
    ['depots', 610],
    ['warnings', 620],
    ['vehicles', 650],
  ];
  for (const [name, z] of panes) {
    const p = map.createPane(name);
    p.style.zIndex = String(z);
  }
  map.getPane('labels')!.style.pointerEvents = 'none';
  map.getPane('coverage')!.style.pointerEvents = 'none';

  L.control.zoom({ position: 'topright' }).addTo(map);
  L.control.scale({ position: 'bottomleft', metric: true, imperial: false, maxWidth: 200 }).addTo(map);
  addCursorReadout(map);
  addHomeButton(map);
  return map;
}

let depthEl: HTMLElement | null = null;

/** Where the pointer read-out shows the depth under the pointer (map/chart.ts fills it). */
export function cursorDepthEl(): HTMLElement | null {
  return depthEl;
}

function addCursorReadout(map: L.Map): void {
  const Readout = L.Control.extend({
    onAdd() {
      const coords = h('span', { class: 'cursor-coords' }, 'move the pointer over the map');
      depthEl = h('span', { class: 'cursor-depth', 'data-testid': 'cursor-depth', hidden: true }, 'depth unknown');
      const el = h('div', { class: 'cursor-readout leaflet-bar', 'data-testid': 'cursor-coords' }, coords, depthEl);
      L.DomEvent.disableClickPropagation(el);
      // the container's own mousemove, not the map's: tasks stop their mouse events from
      // bubbling to the map (a click on a task is not a click on the map), and the read-out
      // must follow the pointer over a task as well
      map.getContainer().addEventListener('mousemove', (e: MouseEvent) => {
        const { lat, lng } = map.mouseEventToLatLng(e);
        coords.textContent = `${lat.toFixed(5)}, ${lng.toFixed(5)}  ·  ${fmtLatLon(lat, lng)}`;
        el.dataset.lat = lat.toFixed(6);
        el.dataset.lon = lng.toFixed(6);
      });
      return el;
    },
  });
  new Readout({ position: 'bottomright' }).addTo(map);
}

function addHomeButton(map: L.Map): void {
  const Home = L.Control.extend({
    onAdd() {
      const btn = h('a', { href: '#', class: 'map-home', title: 'Back to Leixões harbour', role: 'button', 'data-testid': 'map-home' }, '⌂');
      btn.addEventListener('click', (e) => {
        e.preventDefault();
        map.setView(HOME, HOME_ZOOM);
      });
      const bar = h('div', { class: 'leaflet-bar' }, btn);
      L.DomEvent.disableClickPropagation(bar);
      return bar;
    },
  });
  new Home({ position: 'topright' }).addTo(map);
}
