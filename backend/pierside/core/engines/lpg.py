"""LPG-TD, the paper's planner, through the binary that `up-lpg` ships.

We write the problem out with unified-planning's PDDL writer and run the binary ourselves
rather than through up-lpg's engine class: up-lpg refuses the makespan metric, and running it
here lets us ask for several solutions (keeping the shortest, as NEPTUS did), cap CPU time and
memory, and turn a crash, a hang or garbage output into an answer instead of an exception.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import re
import resource
import signal
import subprocess
import tempfile
import time
from pathlib import Path

from ..instance import Instance
from ..pddl_problem import Encoding, encode
from .base import EngineResult, Improvement, ProgressFn, RawStep

# this LPG build crashes on problems with 255 or more objects (measured)
MAX_OBJECTS = 254
MEMORY_LIMIT_BYTES = 2 * 1024**3
_STEP = re.compile(r"^\s*(\d+(?:\.\d*)?)\s*:\s*\(([^()]*)\)\s*\[(\d+(?:\.\d*)?)\]")


def lpg_binary() -> Path | None:
    env = os.environ.get("PIERSIDE_LPG_BINARY")
    if env:
        return Path(env)
    try:
        import up_lpg  # noqa: F401  (the package ships the binary beside its module)
    except Exception:
        return None
    return Path(up_lpg.__file__).resolve().parent / "lpg"


OUTPUT_LIMIT_BYTES = 64 * 1024**2  # any file LPG writes, its log included (RLIMIT_FSIZE)
PR_SET_PDEATHSIG = 1
try:  # loaded before any fork: the child between fork and exec only calls it
    _LIBC: ctypes.CDLL | None = ctypes.CDLL(None, use_errno=True)
except OSError:  # pragma: no cover (not glibc)
    _LIBC = None


def die_with_parent() -> None:
    """Linux: SIGKILL this process when the thread that started it exits (a killed solve takes LPG along)."""
    if _LIBC is not None:
        with contextlib.suppress(Exception):
            _LIBC.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)


def _limits(cpu_s: int) -> None:
    # runs in the child between fork and exec
    resource.setrlimit(resource.RLIMIT_CPU, (cpu_s, cpu_s + 1))
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT_BYTES, MEMORY_LIMIT_BYTES))
    resource.setrlimit(resource.RLIMIT_FSIZE, (OUTPUT_LIMIT_BYTES, OUTPUT_LIMIT_BYTES))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    os.setsid()
    die_with_parent()


def parse_plan_text(text: str, enc: Encoding) -> list[RawStep]:
    """LPG's `t: (ACTION args) [d]` lines -> RawSteps in mission names. ValueError on garbage."""
    steps: list[RawStep] = []
    for line in text.splitlines():
        line = line.split(";", 1)[0].strip()
        if not line:
            continue
        m = _STEP.match(line)
        if not m:
            raise ValueError(f"unreadable plan line: {line[:120]!r}")
        start, body, dur = float(m.group(1)), m.group(2).split(), float(m.group(3))
        if not body:
            raise ValueError(f"empty action in line {line[:120]!r}")
        name, args = body[0].lower(), [a.lower() for a in body[1:]]
        ids = []
        for a in args:
            if a not in enc.names:
                raise ValueError(f"plan names an unknown object {a!r}")
            ids.append(enc.names[a][1])
        steps.append(_raw_step(name, ids, start, dur))
    return steps


def _raw_step(name: str, ids: list[str], start: float, dur: float) -> RawStep:
    try:
        if name == "move":
            v, a, b = ids
            return RawStep(v, "move", None, a, b, start, dur)
        if name == "sample":
            v, t, _x, _p, loc = ids
            return RawStep(v, "sample", t, loc, loc, start, dur)
        if name == "survey":
            v, t, _x, _p, a, b = ids
            return RawStep(v, "survey", t, a, b, start, dur)
        if name in ("communicate", "collect-data"):
            v, t, loc = ids
            return RawStep(v, "communicate", t, loc, loc, start, dur)
    except ValueError as e:
        raise ValueError(f"action {name} has the wrong number of arguments ({len(ids)})") from e
    raise ValueError(f"unknown action {name!r}")


def raw_makespan(steps: list[RawStep]) -> float:
    return max((s.start + (s.duration or 0.0) for s in steps), default=0.0)


def pddl_object_count(inst: Instance) -> int:
    """The objects `pddl_problem.encode` declares: locations, vehicles, payloads used, a task and a phenomenon per task."""
    payloads = {t.payload for t in inst.tasks.values()}
    return len(inst.locations) + len(inst.active_vehicles) + len(payloads) + 2 * len(inst.tasks)


MIN_RUN_S = 0.2  # LPG-TD is not started with less than this left of its limit


class LpgEngine:
    name = "lpg"
    proves_unsolvable = False
    description = "LPG-TD 1.4 (the paper's planner) via up-lpg, on the PDDL domain; keeps the best of several plans"

    def __init__(self, solutions: int = 20, seed: int = 12345) -> None:
        self.solutions = solutions
        self.seed = seed

    def probe(self) -> tuple[bool, str]:
        path = lpg_binary()
        if path is None:
            return False, "up-lpg is not installed"
        if not path.is_file() or not os.access(path, os.X_OK):
            return False, f"LPG binary missing or not executable at {path}"
        with tempfile.TemporaryDirectory(prefix="pierside-lpg-probe-") as tmp:
            rc, log, timed_out = _run([str(path)], tmp, 10.0, 5)
        if rc == 127 and log.startswith("cannot start"):
            return False, f"LPG binary does not run: {log}"
        if timed_out:
            return False, f"LPG binary at {path} did not answer within 10 s"
        if "LPG" not in log:
            said = " ".join(log.split())[:80]
            return False, f"LPG binary at {path} answered with something unexpected (exit {rc}: {said!r})"
        return True, f"LPG-TD at {path}"

    def solve(self, inst: Instance, time_limit_s: float, on_progress: ProgressFn | None = None) -> EngineResult:
        t0 = time.monotonic()
        binary = lpg_binary()
        if binary is None or not binary.exists():
            return EngineResult("error", message="LPG-TD is not installed (up-lpg missing)")
        # counted before encoding: building and writing the PDDL of a mission LPG-TD cannot take
        # costs 10-40 s on a loaded machine (a 100-task mission), far beyond any time limit
        count = pddl_object_count(inst)
        if count > MAX_OBJECTS:
            return EngineResult(
                "error",
                message=(
                    f"LPG-TD cannot take this mission: it has {count} PDDL objects and this LPG "
                    f"build crashes at 255 or more. Use the 'fleet' engine, or split the mission."
                ),
            )
        enc = encode(inst)
        domain, problem = enc.texts()
        pddl = {"domain": domain, "problem": problem}
        with tempfile.TemporaryDirectory(prefix="pierside-lpg-") as tmp:
            d, p, out = Path(tmp, "domain.pddl"), Path(tmp, "problem.pddl"), Path(tmp, "plan")
            d.write_text(domain)
            p.write_text(problem)
            remaining = time_limit_s - (time.monotonic() - t0)
            if remaining < MIN_RUN_S:  # encoding took the limit (a loaded machine): do not overrun it
                return EngineResult("timeout", message=f"no time left for LPG-TD after encoding the mission "
                                    f"({time.monotonic() - t0:.1f} s of {time_limit_s:g} s)", pddl=pddl)
            cmd = [str(binary), "-o", str(d), "-f", str(p), "-n", str(self.solutions), "-out", str(out),
                   "-seed", str(self.seed), "-cputime", str(max(1, int(remaining)))]
            rc, log, timed_out = _run(cmd, tmp, remaining, int(remaining) + 2)
            files = sorted(Path(tmp).glob("plan_*.SOL"), key=lambda f: int(f.stem.rsplit("_", 1)[1]))
            if not files and out.exists():
                files = [out]
            best: list[RawStep] | None = None
            best_text, improvements, first = "", [], None
            for f in files:
                try:
                    steps = parse_plan_text(f.read_text(errors="replace"), enc)
                except ValueError as e:
                    return EngineResult("error", message=f"LPG-TD wrote a plan we cannot read: {e}", pddl=pddl)
                ms = raw_makespan(steps)
                found = f.stat().st_mtime - (time.time() - (time.monotonic() - t0))
                found = max(0.0, min(found, time.monotonic() - t0))
                if first is None:
                    first = found
                if best is None or ms < raw_makespan(best) - 1e-6:
                    best, best_text = steps, _plan_lines(f.read_text(errors="replace"))
                    imp = Improvement(found, ms)
                    improvements.append(imp)
                    if on_progress:
                        on_progress(imp)
        if best is not None:
            pddl["plan"] = best_text
            return EngineResult("solved", steps=best, first_plan_s=first, improvements=improvements, pddl=pddl,
                                message=None if rc == 0 or timed_out else f"LPG-TD exited with {rc} after its plans")
        if timed_out:
            return EngineResult("timeout", message=f"LPG-TD found no plan within {time_limit_s:g} s", pddl=pddl)
        if rc != 0:
            tail = " ".join(log.strip().splitlines()[-3:])[-300:]
            how = f"was killed by signal {-rc}" if rc < 0 else f"exited with code {rc}"
            return EngineResult("error", message=f"LPG-TD {how}: {tail}", pddl=pddl)
        if re.search(r"no solution|unsolvable|goals? .*unreachable", log, re.I):
            return EngineResult("unsolvable", message="LPG-TD proved the goals unreachable", pddl=pddl)
        return EngineResult("timeout", message="LPG-TD stopped without a plan (search limit reached)", pddl=pddl)


def _plan_lines(text: str) -> str:
    return "\n".join(ln.strip() for ln in text.splitlines() if _STEP.match(ln)) + "\n"


def _run(cmd: list[str], cwd: str, wall_s: float, cpu_s: int) -> tuple[int, str, bool]:
    """Run with limits; kill the whole process group at the wall-clock limit.

    The output goes to a file under RLIMIT_FSIZE, not a pipe, so a binary that floods it is
    stopped (SIGXFSZ) instead of filling our memory; we read back only its tail.
    """
    log_path = Path(cwd, "lpg.log")
    try:
        with open(log_path, "wb") as log_fh:
            proc = subprocess.Popen(
                cmd, cwd=cwd, stdin=subprocess.DEVNULL, stdout=log_fh, stderr=subprocess.STDOUT,
                preexec_fn=lambda: _limits(cpu_s),  # noqa: PLW1509 (limits must be set in the child)
            )
    except OSError as e:
        return 127, f"cannot start LPG-TD: {e}", False
    timed_out = False
    try:
        proc.wait(timeout=wall_s)
    except subprocess.TimeoutExpired:
        timed_out = True
        _kill_group(proc.pid)
        proc.wait()
    log = _tail(log_path, 20000)
    rc = proc.returncode
    if rc == -signal.SIGXCPU or (rc == -signal.SIGKILL and timed_out):
        timed_out = True
    return rc, log, timed_out


def _tail(path: Path, n: int) -> str:
    try:
        with open(path, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            fh.seek(max(0, fh.tell() - n))
            return fh.read().decode(errors="replace")
    except OSError:
        return ""


def _kill_group(pid: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pid, signal.SIGKILL)
