"""Planning off the event loop: each solve in its own process, bounded, killable.

A forkserver with the planning core preloaded starts a child in milliseconds; the child gets CPU,
memory and output limits, streams its anytime progress back over a pipe, and is killed at its
deadline. Whatever happens to it (crash, hang, garbage), the caller gets a plan document that
says so, and the server carries on. More requests than slots plus queue are refused at once
(`Busy`, which the routes answer with 503 + Retry-After) instead of piling up.
"""

from __future__ import annotations

import asyncio
import multiprocessing as mp
import os
import resource
import select
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from ..core.deadline import Deadline
from ..core.planner import PlanOutcome, _now
from ..models.mission import Mission
from ..models.plan import PlanDocument

CHILD_MEMORY_BYTES = 4 * 1024**3
CHILD_FILE_BYTES = 256 * 1024**2  # any file a solve writes (PDDL, LPG's output)
# the child plans to the request's deadline (decoding, checking, diagnosis included) and so
# answers in time on its own; the parent kills it this long after the deadline only if it has
# not answered (hung, or starved of CPU on an overloaded machine: then a late plan is still
# better than none), and answers "timeout" itself
KILL_AFTER_S = 10.0
MIN_SOLVE_S = 0.2  # a request that waited in the queue until less than this is left is not started
# kept back from the child's deadline for sending the plan over the pipe, storing it and answering
# (measured ~0.3 s for a 200-task plan on a heavily loaded 2-core machine)
RESPONSE_RESERVE_S = 0.12


class Busy(Exception):
    def __init__(self, retry_after_s: int) -> None:
        super().__init__(f"the planner is busy; retry in {retry_after_s} s")
        self.retry_after_s = retry_after_s


@dataclass
class _Running:
    proc: mp.process.BaseProcess
    cancelled: bool = False


def child_cpu_limit_s(time_limit_s: float) -> int:
    """CPU seconds a solve may use: two threads (search and CP-SAT bound) for the whole limit, plus start-up."""
    return int(2 * (time_limit_s + KILL_AFTER_S)) + 30


def _limit_child(time_limit_s: float) -> None:
    resource.setrlimit(resource.RLIMIT_AS, (CHILD_MEMORY_BYTES, CHILD_MEMORY_BYTES))
    cpu = child_cpu_limit_s(time_limit_s)
    resource.setrlimit(resource.RLIMIT_CPU, (cpu, cpu + 5))
    resource.setrlimit(resource.RLIMIT_FSIZE, (CHILD_FILE_BYTES, CHILD_FILE_BYTES))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    from ..core.engines.lpg import die_with_parent

    die_with_parent()  # the forkserver exits with the server, and takes a running solve with it


def _exit_with(server_pid: int) -> None:
    """End this solve when the server that asked for it dies (even by SIGKILL).

    The forkserver outlives the server while its children run, so a parent-death signal would not
    fire: watch the server itself (a pidfd turns readable when it exits). LPG, started with a
    parent-death signal, goes with us.
    """

    def watch() -> None:
        try:
            fd = os.pidfd_open(server_pid)
        except (OSError, AttributeError):
            fd = None
        if fd is not None:
            select.select([fd], [], [])
        else:  # no pidfd (old kernel): poll
            while True:
                try:
                    os.kill(server_pid, 0)
                except ProcessLookupError:
                    break
                time.sleep(0.5)
        os._exit(70)

    threading.Thread(target=watch, daemon=True, name="exit-with-server").start()


def _child(conn: Any, mission_json: str, engine: str, time_limit_s: float, mission_id: str, plan_id: str,
           server_pid: int | None = None, deadline_at: float | None = None) -> None:
    _limit_child(time_limit_s)
    if server_pid is not None:
        _exit_with(server_pid)
    from ..core.engines.base import Improvement
    from ..core.planner import plan_mission

    def progress(imp: Improvement) -> None:
        conn.send(("progress", imp.t_s, imp.makespan_s))

    mission = Mission.model_validate_json(mission_json)
    # the request's deadline, on the machine-wide monotonic clock: the child's start-up and the
    # parsing above already came out of it
    due = Deadline(deadline_at) if deadline_at is not None else None
    out = plan_mission(mission, engine=engine, time_limit_s=time_limit_s, mission_id=mission_id,
                       plan_id=plan_id, on_progress=progress, deadline=due)
    conn.send(("done", out.plan.model_dump_json(by_alias=True), out.pddl))
    conn.close()


_ctx: Any = None
_ctx_lock = threading.Lock()


def _context() -> Any:
    global _ctx
    with _ctx_lock:
        if _ctx is None:
            _ctx = mp.get_context("forkserver")
            # what a solve needs, imported once: the bound's CP-SAT takes 0.3-2 s to import
            _ctx.set_forkserver_preload(["pierside.core.planner", "pierside.core.engines.lpg",
                                         "pierside.core.engines.fleet.engine", "ortools.sat.python.cp_model"])
        return _ctx


def solve_in_child(
    mission: Mission,
    *,
    engine: str,
    time_limit_s: float,
    mission_id: str,
    plan_id: str,
    on_progress: Callable[[float, float], None] | None = None,
    register: Callable[[_Running], None] | None = None,
    due: Deadline | None = None,
) -> PlanOutcome:
    """Blocking: run one solve in a child process and always come back with a plan document.

    `due` (default: `time_limit_s` from now) is when the answer is due; the child plans to it and
    is killed KILL_AFTER_S later if it has not answered.
    """
    t0 = time.monotonic()
    due = due or Deadline.after(time_limit_s, t0)
    if not _warm.is_set():
        # a cold forkserver (no warm_up at start, as under a test client) imports the planning
        # core first: seconds, a minute on an overloaded machine. That is the server's start-up,
        # not this request's planning: the deadline moves by what it took
        started = time.monotonic()
        warm_up()
        due = Deadline(due.at + time.monotonic() - started)
        t0 = time.monotonic() - (started - t0)
    ctx = _context()
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(child, mission.model_dump_json(), engine, time_limit_s,
                                            mission_id, plan_id, os.getpid(), due.at), daemon=True)
    proc.start()
    child.close()
    running = _Running(proc)
    if register:
        register(running)
    deadline = due.at + KILL_AFTER_S
    result: tuple[str, dict[str, str]] | None = None
    try:
        while time.monotonic() < deadline:
            if not parent.poll(0.1):
                if not proc.is_alive() and not parent.poll(0):
                    break
                continue
            try:
                msg = parent.recv()
            except (EOFError, OSError):
                break
            if msg[0] == "progress" and on_progress:
                on_progress(msg[1], msg[2])
            elif msg[0] == "done":
                result = (msg[1], msg[2])
                break
    finally:
        if proc.is_alive():
            proc.kill()
        proc.join(5)
        parent.close()

    def failed(status: str, message: str) -> PlanOutcome:
        doc = PlanDocument(id=plan_id, mission_id=mission_id, status=status, engine=engine, message=message,
                           solve_time_s=round(time.monotonic() - t0, 3), created_at=_now())
        return PlanOutcome(doc, {})

    if result is not None:
        return PlanOutcome(PlanDocument.model_validate_json(result[0]), result[1])
    if running.cancelled:
        return failed("error", "cancelled by the operator")
    if time.monotonic() >= deadline:
        return failed("timeout", f"the planner did not answer within {deadline - t0:.1f} s and was stopped")
    code = proc.exitcode
    how = f"was killed by signal {-code}" if code is not None and code < 0 else f"exited with code {code}"
    return failed("error", f"the planner process {how} without a plan (out of memory or a crash)")


@dataclass
class Admission:
    """A solve the pool has taken on: counted against its capacity from `admit` until it ends.
    The operator's limit counts from admission: time waiting for a free slot comes out of it."""

    due: Deadline
    time_limit_s: float
    ended: bool = False


class Solves(Protocol):
    """Where the server's solves go: this process's `SolverPool`, or the workers' queue
    (`solve_jobs.JobPool`, several servers on PostgreSQL)."""

    stores_plans: bool  # True: the solver stores the plan and says `done` itself

    @property
    def load(self) -> dict[str, int]: ...
    def ensure_capacity(self, time_limit_s: float) -> None: ...
    def admit(self, time_limit_s: float) -> Admission: ...
    def end(self, admission: Admission) -> None: ...
    async def cancel_solve(self, plan_id: str) -> bool: ...
    async def solve(self, mission: Mission, *, engine: str, time_limit_s: float, mission_id: str, plan_id: str,
                    on_progress: Callable[[float, float], None] | None = None,
                    admission: Admission | None = None) -> PlanOutcome: ...


class SolverPool:
    stores_plans = False

    def __init__(self, max_solves: int = 2, max_queue: int = 4) -> None:
        self.max_solves = max(1, max_solves)
        self.max_queue = max(0, max_queue)
        self._sem = asyncio.Semaphore(self.max_solves)
        self._pending = 0
        self._running: dict[str, _Running] = {}

    @property
    def load(self) -> dict[str, int]:
        return {"running": len(self._running), "pending": self._pending, "slots": self.max_solves,
                "queue": self.max_queue}

    def ensure_capacity(self, time_limit_s: float) -> None:
        if self._pending >= self.max_solves + self.max_queue:
            raise Busy(retry_after_s=max(1, int(time_limit_s)))

    def admit(self, time_limit_s: float) -> Admission:
        """Busy when over capacity; else the solve is counted now (synchronously, so nothing can
        come between the check and the count), to be run by `solve(..., admission=)`."""
        self.ensure_capacity(time_limit_s)
        self._pending += 1
        return Admission(Deadline.after(time_limit_s), time_limit_s)

    def end(self, admission: Admission) -> None:
        """Its place freed (by `solve` when it ends; by the caller if it never calls `solve`)."""
        if not admission.ended:
            admission.ended = True
            self._pending -= 1

    def cancel(self, plan_id: str) -> bool:
        r = self._running.get(plan_id)
        if r is None:
            return False
        r.cancelled = True
        r.proc.kill()
        return True

    async def cancel_solve(self, plan_id: str) -> bool:
        return self.cancel(plan_id)

    async def solve(
        self,
        mission: Mission,
        *,
        engine: str,
        time_limit_s: float,
        mission_id: str,
        plan_id: str,
        on_progress: Callable[[float, float], None] | None = None,
        admission: Admission | None = None,
    ) -> PlanOutcome:
        admission = admission or self.admit(time_limit_s)
        due = admission.due
        try:
            async with self._sem:
                if due.left() < MIN_SOLVE_S:
                    doc = PlanDocument(id=plan_id, mission_id=mission_id, status="timeout", engine=engine,
                                       message=f"the planner was busy for the whole time limit ({time_limit_s:g} s)",
                                       solve_time_s=round(time_limit_s - due.left(), 3), created_at=_now())
                    return PlanOutcome(doc, {})
                def register(r: _Running) -> None:
                    self._running[plan_id] = r

                try:
                    return await asyncio.to_thread(
                        solve_in_child, mission, engine=engine, time_limit_s=time_limit_s, mission_id=mission_id,
                        plan_id=plan_id, on_progress=on_progress, register=register,
                        due=due.earlier(RESPONSE_RESERVE_S))
                finally:
                    self._running.pop(plan_id, None)
        finally:
            self.end(admission)


_warm = threading.Event()


def warm_up() -> None:
    """Start the forkserver now so the first plan request does not pay for it."""
    ctx = _context()
    p = ctx.Process(target=os.getpid)
    p.start()
    p.join(30)
    _warm.set()
