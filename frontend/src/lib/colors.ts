// Colours chosen for contrast on a light, sunlit screen.
const PAYLOAD: Record<string, string> = {
  sidescan: '#0b57d0',
  multibeam: '#7b1fa2',
  edgetech: '#00796b',
  camera: '#c25100',
  ctd: '#2e7d32',
};
const EXTRA = ['#ad1457', '#4e342e', '#283593', '#00838f', '#9e7c00', '#5d4037'];

function hash(s: string): number {
  let x = 0;
  for (let i = 0; i < s.length; i++) x = (x * 31 + s.charCodeAt(i)) | 0;
  return Math.abs(x);
}

export function payloadColor(p: string): string {
  return PAYLOAD[p] ?? EXTRA[hash(p) % EXTRA.length];
}

// vehicles: red, black, magenta, brown… kept apart from the payload colours (blue, purple, teal, orange, green)
export const VEHICLE_COLORS = ['#d50000', '#111111', '#c51162', '#795548', '#ff6d00', '#00897b', '#6200ea', '#558b2f', '#0091ea', '#9e9d24'];

/** A stable colour for a vehicle: by its index in the fleet, else by a hash of its id. */
export function vehicleColor(id: string, order: string[]): string {
  const i = order.indexOf(id);
  return VEHICLE_COLORS[(i >= 0 ? i : hash(id)) % VEHICLE_COLORS.length];
}

export const ACTION_COLORS: Record<string, string> = {
  move: '#607d8b',
  survey: '#1565c0',
  sample: '#ef6c00',
  communicate: '#2e7d32',
};
