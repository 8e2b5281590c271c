// Leaflet with geoman. geoman's bundle extends the global `L`, so Leaflet is put on window
// before geoman is imported (ES modules evaluate imports in order).
import L from 'leaflet';
import 'leaflet/dist/leaflet.css';

(window as unknown as { L: typeof L }).L = L;

export default L;
