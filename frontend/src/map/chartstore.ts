// Raster chart files (PMTiles) kept in this browser's IndexedDB, so they survive a reload like
// the GeoJSON layers in localStorage. The File itself is stored (structured clone), never sent.
const DB = 'pierside';
const STORE = 'charts';

export interface StoredChart {
  id: string;
  name: string;
  file: Blob;
  visible: boolean;
}

function open(): Promise<IDBDatabase> {
  return new Promise((resolve, reject) => {
    if (typeof indexedDB === 'undefined') return reject(new Error('no IndexedDB in this browser'));
    const req = indexedDB.open(DB, 1);
    req.onupgradeneeded = () => {
      if (!req.result.objectStoreNames.contains(STORE)) req.result.createObjectStore(STORE, { keyPath: 'id' });
    };
    req.onsuccess = () => resolve(req.result);
    req.onerror = () => reject(req.error ?? new Error('IndexedDB refused'));
  });
}

async function tx<T>(mode: IDBTransactionMode, fn: (s: IDBObjectStore) => IDBRequest<T>): Promise<T> {
  const db = await open();
  try {
    return await new Promise<T>((resolve, reject) => {
      const t = db.transaction(STORE, mode);
      const r = fn(t.objectStore(STORE));
      t.oncomplete = () => resolve(r.result);
      t.onerror = () => reject(t.error ?? r.error ?? new Error('IndexedDB transaction failed'));
      t.onabort = () => reject(t.error ?? new Error('IndexedDB transaction aborted'));
    });
  } finally {
    db.close();
  }
}

export const chartStore = {
  all: () => tx<StoredChart[]>('readonly', (s) => s.getAll() as IDBRequest<StoredChart[]>),
  put: (c: StoredChart) => tx('readwrite', (s) => s.put(c)),
  remove: (id: string) => tx('readwrite', (s) => s.delete(id)),
};
