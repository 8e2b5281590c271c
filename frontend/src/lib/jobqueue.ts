// A queue of background jobs (the coverage estimates): a few at a time, the latest job per id, and
// none started while the operator's own request holds the queue.

/** Jobs keyed by id, at most `max` running at once, none started while held. */
export class JobQueue {
  private queue = new Map<string, () => Promise<void>>();
  private inFlight = 0;
  private held = 0;

  constructor(private readonly max: number) {}

  get running(): number {
    return this.inFlight;
  }

  get waiting(): number {
    return this.queue.size;
  }

  /** Runs `job` (the latest one for `id`) when fewer than `max` jobs are out and nothing holds the queue. */
  add(id: string, job: () => Promise<void>): void {
    this.queue.set(id, job); // an id added again while waiting keeps its place with the new job
    this.pump();
  }

  drop(id: string): void {
    this.queue.delete(id);
  }

  /** Starts no new job until `work` is done and then `settle` has resolved; jobs already out go on. */
  async whileHeld<T>(work: () => Promise<T>, settle: () => Promise<void> = () => Promise.resolve()): Promise<T> {
    this.held++;
    try {
      return await work();
    } finally {
      await settle();
      this.held--;
      this.pump();
    }
  }

  private pump(): void {
    while (this.held === 0 && this.inFlight < this.max && this.queue.size) {
      const [id, job] = this.queue.entries().next().value as [string, () => Promise<void>];
      this.queue.delete(id);
      this.inFlight++;
      void job().finally(() => {
        this.inFlight--;
        this.pump();
      });
    }
  }
}
