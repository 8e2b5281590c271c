// Pierside operator console: wires the modules together.
import type L from 'leaflet';
import './style.css';
import { api } from './api/client';
import { initAuth } from './auth';
import { chart } from './chart';
import { CoverageLayer } from './coverage';
import { resumeStored } from './execution';
import { addBasemap } from './map/basemap';
import { DepthLayer, KeepOutLayer, WarningLayer, installDepthReadout } from './map/chart';
import { DepotLayer } from './map/depots';
import { DrawingLayer, deleteSelected } from './map/drawing';
import { HOME, HOME_ZOOM, createMap } from './map/mapview';
import { ChartOverlays, chartPanel } from './map/overlays';
import { RouteLayer } from './map/routes';
import { SystemLayer } from './map/systems';
import { VehicleLayer } from './map/vehicles';
import { refreshMissionList, saveMission } from './missions';
import { initDiagnosisPanel } from './panels/diagnosis';
import { initExecutionPanel } from './panels/execution';
import { initFleetPanel } from './panels/fleet';
import { initPanelToggles } from './panels/layout';
import { initMissionPanel } from './panels/mission';
import { initPlanPanel } from './panels/plan';
import { initTasksPanel } from './panels/tasks';
import { initVehiclesPanel } from './panels/vehicles';
import { GanttTimeline } from './panels/timeline';
import { initToolbar } from './panels/toolbar';
import { refreshPlans } from './planning';
import { watchServer } from './server';
import { installShortcuts, toggleHelp } from './shortcuts';
import { startSystemsPolling } from './systems';
import { installTestHook, store } from './state';
import { $, h, reportError, section } from './ui';

function boot(): void {
  installTestHook();
  initAuth($('#auth'));

  const map = createMap($('#map'));
  const landStatus = (s: string) => {
    $('#map').dataset.land = s;
  };
  addBasemap(map, landStatus);
  const charts = new ChartOverlays(map);
  const depth = new DepthLayer(map);
  const keepOut = new KeepOutLayer(map);
  const drawing = new DrawingLayer(map);
  const depots = new DepotLayer(map);
  const coverageLayer = new CoverageLayer(map);
  const routes = new RouteLayer(map);
  const vehicles = new VehicleLayer(map);
  new SystemLayer(map);
  new WarningLayer(map);
  installDepthReadout(map);
  chart.refresh();

  const fitTasks = () => {
    drawing.fitAll();
  };

  initToolbar($('#toolbar'), {
    setMode: (m) => drawing.setMode(m),
    deleteSelected,
    undo: () => store.undoEdit(),
    redo: () => store.redoEdit(),
    fitTasks,
    help: () => toggleHelp(),
  });

  const left = $('#left');
  const right = $('#right');
  initMissionPanel(left, { importChart: () => void charts.importFile(), zoomToKeepOut: (id) => keepOut.zoomTo(id) });
  initFleetPanel(left, {
    mapCenter: () => {
      const c = map.getCenter();
      return [c.lng, c.lat];
    },
    placeDepot: (id) => depots.startPlacing(id),
    centreOn: (p) => map.setView([p[1], p[0]], Math.max(map.getZoom(), 15)),
  });
  initTasksPanel(left, { zoomTo: (id) => drawing.zoomTo(id), setCoverageVisible: (v) => coverageLayer.setVisible(v) });
  left.append(
    section(
      'layers',
      'Chart layers',
      chartPanel(charts, [
        { label: 'depth (when the mission has soundings)', testid: 'toggle-depth', checked: true, onChange: (v) => depth.setVisible(v) },
        { label: 'keep-out areas', testid: 'toggle-keepout', checked: true, onChange: (v) => keepOut.setVisible(v) },
        { label: 'plan routes', testid: 'toggle-routes', checked: true, onChange: (v) => routes.setVisible(v) },
        { label: 'coverage lines', testid: 'toggle-coverage', checked: true, onChange: (v) => coverageLayer.setVisible(v) },
      ]),
      h('p', { class: 'muted small' }, 'Add a GeoJSON chart (soundings, restricted areas, wrecks…) or a raster PMTiles chart (a scanned nautical chart) with “Add chart layer” under Files. It is read here, never uploaded, and kept in this browser. MBTiles (SQLite) is not read: convert it to .pmtiles first (pmtiles convert chart.mbtiles chart.pmtiles).'),
    ),
  );

  const planCtl = initPlanPanel(right);
  initDiagnosisPanel(right, { engine: planCtl.engine, timeLimit: planCtl.timeLimit, zoomTo: (id) => drawing.zoomTo(id) });
  initExecutionPanel(right, {
    drawContact: () => drawing.setMode('point'),
    fitVehicles: () => vehicles.fit(),
    setTrails: (v) => vehicles.setTrails(v),
  });
  initVehiclesPanel(right);

  const timeline = new GanttTimeline($('#timeline'));
  initResizer(map, timeline);
  const panels = initPanelToggles($('.layout'), $('.center'), () => {
    map.invalidateSize({ pan: false });
    timeline.redraw();
  });

  installShortcuts({
    plan: planCtl.plan,
    drawArea: () => drawing.setMode('polygon'),
    drawRect: () => drawing.setMode('rectangle'),
    drawPoint: () => drawing.setMode('point'),
    drawKeepOut: () => drawing.setMode('keepout'),
    editMode: () => drawing.setMode('edit'),
    dragMode: () => drawing.setMode('drag'),
    removeMode: () => drawing.setMode('remove'),
    deleteSelected,
    save: () => void saveMission(),
    undo: () => store.undoEdit(),
    redo: () => store.redoEdit(),
    escape: () => {
      drawing.setMode(null);
      depots.stopPlacing();
    },
    fitTasks,
    home: () => map.setView(HOME, HOME_ZOOM),
    fitTimeline: () => timeline.fit(),
    toggleLeft: () => panels.toggle('left'),
    toggleRight: () => panels.toggle('right'),
  });

  // another mission document: list its plans (none for a mission not stored yet)
  store.events.on('mission', ({ change }) => {
    if (change === 'replaced') void refreshPlans(store.missionId);
  });
  store.events.on('plan', (p) => {
    if (p && p.status !== 'solved' && p.diagnosis?.infeasible_tasks.length) {
      // show the operator where the trouble is
      const first = p.diagnosis.infeasible_tasks[0];
      if (store.mission.tasks.some((t) => t.id === first)) drawing.zoomTo(first);
    }
  });
  window.addEventListener('beforeunload', (e) => {
    if (store.dirty && store.mission.tasks.length && !store.readOnly) {
      e.preventDefault();
      e.returnValue = '';
    }
  });

  void loadServerData();
  watchServer($('#server-status'));
  startSystemsPolling();
}

async function loadServerData(): Promise<void> {
  try {
    store.setCatalogue(await api.payloads());
  } catch (e) {
    // fall back to the contract's built-in catalogue so the console stays usable
    store.setCatalogue({
      sidescan: { power_w: 4, swath_m: 30 },
      multibeam: { power_w: 5, swath_m: 15 },
      edgetech: { power_w: 27, swath_m: 50 },
      camera: { power_w: 50, swath_m: 5 },
      ctd: { power_w: 0, swath_m: 100 },
    });
    reportError(e, 'Reading the payload catalogue');
  }
  try {
    store.setEngines(await api.engines());
  } catch (e) {
    reportError(e, 'Reading the planning engines');
  }
  await refreshMissionList();
  await resumeStored();
}

function initResizer(map: L.Map, timeline: GanttTimeline): void {
  const bar = $('#resizer');
  const tl = $('#timeline');
  let startY = 0;
  let startH = 0;
  const move = (e: PointerEvent) => {
    const hgt = Math.max(90, Math.min(window.innerHeight * 0.7, startH - (e.clientY - startY)));
    tl.style.height = `${hgt}px`;
  };
  const up = () => {
    window.removeEventListener('pointermove', move);
    window.removeEventListener('pointerup', up);
    map.invalidateSize();
    timeline.redraw();
  };
  bar.addEventListener('pointerdown', (e) => {
    startY = e.clientY;
    startH = tl.getBoundingClientRect().height;
    window.addEventListener('pointermove', move);
    window.addEventListener('pointerup', up);
  });
  window.addEventListener('resize', () => map.invalidateSize());
}


boot();
