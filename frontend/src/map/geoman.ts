import L from './leaflet';
import '@geoman-io/leaflet-geoman-free';
import '@geoman-io/leaflet-geoman-free/dist/leaflet-geoman.css';

// Only layers created with pmIgnore: false (the mission's tasks) are editable; the basemap,
// routes and markers are left alone by geoman's global modes.
L.PM.setOptIn(true);

export default L;
