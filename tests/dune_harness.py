"""A minimal IMC console for the DUNE tests: start a DUNE, send it a plan, time its maneuvers.

Test-only, on purpose small (the product's IMC link is elsewhere): one UDP socket on loopback,
`Announce` and `Heartbeat` at 1 Hz to the vehicle, `PlanControl` START with a request id, and
from what DUNE sends only the messages used here, chosen by the header's message id before
anything is decoded (DUNE sends ~8,000 messages/s at x10).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import struct
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import imcpy
from requirements import DUNE_DIR

OWN_ID = 0x4201  # this test console's IMC id (a CCU address outside DUNE's vehicles)
_KEEP = {
    imcpy.PlanControl().msg_id,
    imcpy.PlanControlState().msg_id,
    imcpy.EntityList().msg_id,
    imcpy.VehicleState().msg_id,
}
_HDR = struct.Struct("<HHHdHBHB")  # sync, mgid, size, timestamp, src, src_ent, dst, dst_ent


@dataclass
class Run:
    """What one plan did on DUNE: the result and each maneuver's start/end in vehicle seconds."""

    result: str  # "completed" | "failed" | "timeout" | "refused"
    info: list[str] = field(default_factory=list)
    # man_id -> [start, end] in the vehicle's clock, seconds since `t0`
    maneuvers: dict[str, list[float]] = field(default_factory=dict)
    errors: list[str] = field(default_factory=list)

    def durations(self) -> dict[str, float]:
        return {k: v[1] - v[0] for k, v in self.maneuvers.items() if len(v) == 2}


class Dune:
    """One DUNE (start-dune) on instance K, its telemetry to 127.0.0.1:`own_port`."""

    def __init__(self, vehicle: str, instance: int, own_port: int, *, mult: float = 10,
                 altimeter: bool = True, lat: float = 41.186, lon: float = -8.704,
                 ini: tuple[Path, ...] = ()) -> None:
        self.vehicle, self.mult = vehicle, float(mult)
        self.addr = ("127.0.0.1", 6002 + instance)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", own_port))
        self.sock.settimeout(0.05)
        self.workdir = tempfile.mkdtemp(prefix=f"dune-test-{instance}-")  # DUNE's db, logs, binary copy
        self.log = open(Path(os.environ.get("TMPDIR", "/tmp")) / f"dune-test-{instance}.log", "wb")  # noqa: SIM115
        self.proc = subprocess.Popen(
            [str(DUNE_DIR / "start-dune"), "--vehicle", vehicle, "--instance", str(instance),
             "--peer", f"127.0.0.1:{own_port}", "--mult", f"{mult:g}", "--altimeter",
             "true" if altimeter else "false", "--lat", str(lat), "--lon", str(lon), "--workdir", self.workdir,
             *(x for f in ini for x in ("--ini", str(f)))],
            stdout=self.log, stderr=subprocess.STDOUT, start_new_session=True)
        self.imc_id: int | None = None
        self._last_beat = 0.0
        # the vehicle's clock (its messages' timestamps): DUNE's clock runs x`mult` in simulation,
        # so absolute times for it (ScheduledGoto arrivals) are in this clock, not the wall's
        self.clock = 0.0

    # -- transport --------------------------------------------------------------------------
    def send(self, msg: object) -> None:
        msg.src = OWN_ID  # type: ignore[attr-defined]
        if self.imc_id is not None:
            msg.dst = self.imc_id  # type: ignore[attr-defined]
        msg.set_timestamp_now()  # type: ignore[attr-defined]
        self.sock.sendto(bytes(imcpy.Packet.serialize(msg)), self.addr)

    def _beat(self) -> None:
        now = time.monotonic()
        if now - self._last_beat < 1.0:
            return
        self._last_beat = now
        ann = imcpy.Announce()
        ann.sys_name = "pierside-test"
        ann.sys_type = imcpy.SystemType.CCU
        ann.owner = 0xFFFF
        ann.services = f"imc+udp://127.0.0.1:{self.sock.getsockname()[1]}/"
        self.send(ann)
        self.send(imcpy.Heartbeat())

    def recv(self) -> object | None:
        """The next kept message from the vehicle (None after 50 ms of nothing kept)."""
        self._beat()
        try:
            data, _ = self.sock.recvfrom(65535)
        except TimeoutError:
            return None
        if len(data) < _HDR.size:
            return None
        _sync, mgid, _size, ts, src, *_ = _HDR.unpack_from(data)
        self.clock = max(self.clock, ts)
        if mgid not in _KEEP:
            return None
        self.imc_id = src  # only the vehicle sends to this socket (DUNE's Announce goes elsewhere)
        msg = imcpy.Packet.deserialize(data)
        return msg

    # -- operations -------------------------------------------------------------------------
    def wait_ready(self, timeout_s: float = 30.0) -> None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            m = self.recv()
            if (m is not None and m.msg_name == "VehicleState"
                    and m.op_mode == imcpy.VehicleState.OperationModeEnum.SERVICE):
                return
        raise RuntimeError(f"{self.vehicle}: not ready after {timeout_s} s")

    def settle(self, seconds: float) -> None:
        """Keep reading (and heart-beating) for a while, wall seconds."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.recv()

    def entity_labels(self, timeout_s: float = 10.0) -> list[str]:
        """The labels of the vehicle's EntityList (asked for with a QUERY)."""
        q = imcpy.EntityList()
        q.op = imcpy.EntityList.OperationEnum.QUERY
        end, asked = time.monotonic() + timeout_s, 0.0
        while time.monotonic() < end:
            if time.monotonic() - asked > 2.0:
                self.send(q)
                asked = time.monotonic()
            m = self.recv()
            if m is not None and m.msg_name == "EntityList" and m.op == imcpy.EntityList.OperationEnum.REPORT:
                return [kv.split("=", 1)[0] for kv in m.list.split(";") if kv]
        raise RuntimeError("no EntityList")

    def run_plan(self, spec: object, *, t0: float | None = None, timeout_s: float = 180.0,
                 retries: int = 6) -> Run:
        """Start the PlanSpecification and follow it to its end. Maneuver times are in the
        vehicle's clock from `t0` (default: when DUNE said "plan loaded")."""
        run = Run(result="timeout")
        req = 0
        fixed_t0 = t0
        sent_at = 0.0
        current: str | None = None
        deadline = time.monotonic() + timeout_s
        loaded = False
        while time.monotonic() < deadline:
            if not loaded and time.monotonic() - sent_at > 3.0:
                if req >= retries:
                    run.result = "refused"
                    return run
                req += 1
                pc = imcpy.PlanControl()
                pc.type = imcpy.PlanControl.TypeEnum.REQUEST
                pc.op = imcpy.PlanControl.OperationEnum.START
                pc.request_id = req
                pc.plan_id = spec.plan_id  # type: ignore[attr-defined]
                pc.arg = spec
                self.send(pc)
                sent_at = time.monotonic()
            m = self.recv()
            if m is None:
                continue
            now = self.clock
            if m.msg_name == "PlanControl" and m.type != imcpy.PlanControl.TypeEnum.REQUEST:
                run.info.append(m.info)
                if m.type == imcpy.PlanControl.TypeEnum.SUCCESS and 0 < m.request_id <= req and not loaded:
                    loaded, t0 = True, (now if fixed_t0 is None else fixed_t0)
                elif m.type == imcpy.PlanControl.TypeEnum.FAILURE:
                    if not loaded and "CPU usage" in m.info:
                        sent_at -= 1.0  # DUNE refuses plans right after start: send again soon
                        continue
                    run.result = "failed"
                    run.errors.append(m.info)
                    self._close_current(run, current, now, t0)
                    return run
                if loaded and "plan completed" in m.info:
                    self._close_current(run, current, now, t0)
                    run.result = "completed"
                    return run
            elif (m.msg_name == "PlanControlState" and not loaded and m.plan_id == spec.plan_id  # type: ignore[attr-defined]
                  and m.state == imcpy.PlanControlState.StateEnum.EXECUTING):
                # it runs our plan though its answer was not read yet (a starved reader): sending
                # START again would restart the plan from where the vehicle is now (seen: 3 s in)
                loaded, t0 = True, (now if fixed_t0 is None else fixed_t0)
                current = m.man_id or None
                if current:
                    run.maneuvers.setdefault(current, [now - t0])
            elif m.msg_name == "PlanControlState" and loaded and t0 is not None:
                if m.state == imcpy.PlanControlState.StateEnum.EXECUTING and m.man_id and m.man_id != current:
                    self._close_current(run, current, now, t0)
                    current = m.man_id
                    run.maneuvers.setdefault(current, [now - t0])
            elif m.msg_name == "VehicleState" and m.last_error and m.last_error not in run.errors:
                run.errors.append(m.last_error)
        return run

    def _close_current(self, run: Run, current: str | None, now: float, t0: float | None) -> None:
        if current is not None and t0 is not None and len(run.maneuvers.get(current, [])) == 1:
            run.maneuvers[current].append(now - t0)

    def stop(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.close()
        if self.proc.poll() is None:
            self.proc.terminate()  # start-dune execs dune: this PID is DUNE's
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self.log.close()
        shutil.rmtree(self.workdir, ignore_errors=True)


def start_vehicles(vehicles: list[tuple[int, str, float, float]], peer: str, mult: float,
                   work: Path, more_peers: tuple[str, ...] = (), args: tuple[str, ...] = ()) -> list[subprocess.Popen]:
    """One start-dune per (instance, vehicle, lon, lat), telemetry to `peer` (and `more_peers`, all
    on loopback), logs and work dirs in `work`, more start-dune `args` (e.g. "--lost-comms", "30").
    The caller stops them with `stop_vehicles`, by their PIDs, whatever happens."""
    assert all(p.startswith("127.0.0.1:") for p in (peer, *more_peers)), "loopback only"
    extra = [x for p in more_peers for x in ("--peer", p)]
    procs: list[subprocess.Popen] = []
    try:
        for k, name, lon, lat in vehicles:
            with open(work / f"dune-{k}.log", "wb") as log:
                procs.append(subprocess.Popen(
                    [str(DUNE_DIR / "start-dune"), "--vehicle", name, "--instance", str(k), "--peer", peer, *extra,
                     "--lat", str(lat), "--lon", str(lon), "--mult", f"{mult:g}", "--workdir", str(work / f"run-{k}"),
                     *args],
                    stdout=log, stderr=subprocess.STDOUT))
    except BaseException:
        stop_vehicles(procs)
        raise
    return procs


class Watch:
    """A second, passive peer of the DUNE: what they said about their plans, in their own clocks.

    A reader thread on its own loopback socket keeps, per IMC system, every PlanControl answer and
    every PlanControlState change with the message's header timestamp (the vehicle's clock), so a test
    can hold what Pierside reports against what DUNE said, with no code of Pierside's in between.
    `abort(instance)` sends DUNE an IMC Abort from here, as another console would."""

    OWN_ID = 0x4202
    _PC, _PCS = imcpy.PlanControl().msg_id, imcpy.PlanControlState().msg_id

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.2)
        self.address = f"127.0.0.1:{port}"
        self.clock: dict[int, float] = {}  # src -> newest timestamp
        self.answers: dict[int, list[tuple[float, str, str, str, str]]] = {}  # (ts, type, op, plan_id, info)
        self.states: dict[int, list[tuple[float, str, str, str, str]]] = {}  # (ts, state, plan_id, man_id, outcome)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="dune-watch", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, _ = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            if len(data) < _HDR.size:
                continue
            _sync, mgid, _size, ts, src, *_ = _HDR.unpack_from(data)
            if src == self.OWN_ID:
                continue
            self.clock[src] = max(self.clock.get(src, 0.0), ts)
            if mgid not in (self._PC, self._PCS):
                continue
            m = imcpy.Packet.deserialize(data)
            if m is None:
                continue
            if mgid == self._PC:
                self.answers.setdefault(src, []).append((ts, m.type.name, m.op.name, m.plan_id, m.info))
            else:
                row = (ts, m.state.name, m.plan_id, m.man_id, m.last_outcome.name)
                got = self.states.setdefault(src, [])
                if not got or got[-1][1:] != row[1:]:
                    got.append(row)

    def answer(self, src: int, plan_prefix: str, info: str) -> float | None:
        """The timestamp of the vehicle's first PlanControl SUCCESS to a START of a plan with this prefix
        whose info is `info` ("plan loaded", "plan completed")."""
        for ts, typ, op, plan_id, words in list(self.answers.get(src, [])):
            if typ == "SUCCESS" and op == "START" and plan_id.startswith(plan_prefix) and words == info:
                return ts
        return None

    def maneuvers(self, src: int, plan_prefix: str) -> list[tuple[float, str]]:
        """(timestamp, man_id) of each maneuver the vehicle executed of that plan, in order."""
        out: list[tuple[float, str]] = []
        for ts, state, plan_id, man_id, _o in list(self.states.get(src, [])):
            if state == "EXECUTING" and plan_id.startswith(plan_prefix) and man_id and (not out or out[-1][1] != man_id):
                out.append((ts, man_id))
        return out

    def abort(self, instance: int, dst: int) -> None:
        """IMC Abort to DUNE instance K (udp 127.0.0.1:6002+K), announced first as a console does."""
        addr = ("127.0.0.1", 6002 + instance)
        ann = imcpy.Announce()
        ann.sys_name, ann.sys_type, ann.owner = "pierside-test-watch", imcpy.SystemType.CCU, 0xFFFF
        ann.services = f"imc+udp://{self.address}/"
        for msg in (ann, imcpy.Heartbeat(), imcpy.Abort()):
            msg.src, msg.dst = self.OWN_ID, dst
            msg.set_timestamp_now()
            self.sock.sendto(bytes(imcpy.Packet.serialize(msg)), addr)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


def stop_vehicles(procs: list[subprocess.Popen]) -> None:
    """SIGTERM each (DUNE shuts down within a few seconds), SIGKILL what is still there after 15 s."""
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)


# -- DUNE on a loaded machine ------------------------------------------------------------------------
# what an operator sends again after: DUNE's own refusals under load, and a DUNE too busy to answer in 15 s
TRANSIENT = ("CPU usage is too high", "entity state timeout", "no answer from lauv-noptilus-")
# what a DUNE starved of CPU fails a running plan with (seen in a full run with other work on
# the machine: "Path Control: entity state timeout", "vehicle state timeout"); the execution then
# ends `failed` in those words, as it should, and the operator runs it again
OVERLOAD = ("entity state timeout", "vehicle state timeout", "CPU usage is too high", "status not reported",
            "along-track divergence")  # the last: a CI run, the boxes' deep water, a starved control loop
RUNS = 3


class Overloaded(Exception):
    """DUNE failed the plan for want of CPU (OVERLOAD): the run is tried again."""


def check_overload(ex: dict) -> dict:
    """An execution view; Overloaded when DUNE failed it for want of CPU."""
    if ex["status"] == "failed" and any(w in (ex.get("message") or "") for w in OVERLOAD):
        raise Overloaded(ex["message"])
    return ex


def overload_retried(test):  # noqa: ANN001, ANN201 - a test function, wrapped
    """Run the test again (up to RUNS times) when DUNE failed its plan for want of CPU; after RUNS,
    a failure (never a skip: a test that gives up half-way would pass broken)."""
    import functools

    import pytest

    @functools.wraps(test)
    def run(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        said: list[str] = []
        for _ in range(RUNS):
            try:
                return test(*args, **kwargs)
            except Overloaded as e:
                said.append(str(e))
                print("DUNE failed the plan under load, running again:", e)
        pytest.fail(f"DUNE failed the plan under load {RUNS} times: {said}")
    return run
