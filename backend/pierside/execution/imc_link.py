"""IMC over UDP to vehicles running DUNE: the systems heard, Pierside's own identity, plan commands.

What is taken: datagrams from the configured peers only (host and source port: DUNE sends from
the port it listens on, measured: a vehicle on udp 6005 sends from 127.0.0.1:6005), and of those
only the messages used (`USED`): Announce, EstimatedState, PlanControlState, VehicleState,
PlanControl, EntityList, FuelLevel, GpsFix, LogBookEntry, OperationalLimits, PlanDB. Everything else is dropped on its 20-byte
header (sync 0xFE54, mgid, size, timestamp, src, src_ent, dst, dst_ent; little endian) without
being decoded. Our own messages echoed back by a vehicle (src == our id) are dropped too.

The vehicle's clock: every datagram's header timestamp is the vehicle's own clock (DUNE stamps
each message as it sends it). The reader keeps, per system, the latest timestamp and when it was
received; from those the link knows the vehicle's clock now (`ImcSystemState.vehicle_now`), how far
it is from ours (`clock_offset_s`) and its rate against ours (`clock_rate`, over up to 30 s of
samples: 1 for a real vehicle, DUNE's `--mult` for a simulated one, measured 9.999 at x10). Every
`LinkEvent` carries the timestamp of the message that made it (`ts`): an execution on real
vehicles is timed by these, never by our wall clock. A timestamp older than the newest one seen
(our own Heartbeat echoed back, 50-70 s behind a DUNE at x10) never moves the clock back. When
each datagram came is the kernel's stamp (SO_TIMESTAMPNS, Linux), not when the reader got to it:
on a loaded machine the reader falls behind by up to a second or so, which at x10 would be 10 s of
the vehicle's clock in its rate and its "now" (measured: a rate of 8.85 for 10 with the reader's
own times at load 21 on 2 cores).

What is sent, only to the peers: `Announce` (sys_name "pierside", CCU) at start and every 10 s;
a `Heartbeat` at 1 Hz to every peer (NEPTUS beats to every system it holds a connection with;
the peers are exactly those here); `EntityList` QUERY to a system whose entity list was not heard
(every 5 s until it is); `PlanControl` REQUEST START/STOP with a fresh request id, re-sent every
1.5 s until the vehicle's SUCCESS or FAILURE with that request id, or the deadline (START either with
the PlanSpecification as arg or, `start_plan_by_id`, naming a plan of the vehicle's database);
`PlanDB` REQUEST SET / GET / GET_INFO / DEL with a fresh request id, re-sent the same way until its
SUCCESS or FAILURE (DUNE answers IN_PROGRESS first, then SUCCESS "OK (new entry)" / "OK (updated)"
with a PlanDBInformation whose md5 is that of the plan's serialized fields; a GET's SUCCESS carries
the PlanSpecification); `OperationalLimits` followed by `GetOperationalLimits` (as NEPTUS's
OperationLimits panel does), both re-sent until the vehicle's OperationalLimits says back exactly
what was sent, or the deadline (`set_limits`; `read_limits` only asks); `Abort` (the
emergency: DUNE stops its plan, goes to ERROR then SERVICE, and surfaces), re-sent every 0.5 s
until the vehicle says it took it or the deadline.

Names: a system is named by its `Announce` sys_name. DUNE's UDP transport here does not forward
Announce to its static destinations (measured: 0 Announce among 156,695 datagrams in 20 s from
lauv-noptilus-1 at x10; its Announce goes to the discovery ports, which we do not take), so the
name falls back to DUNE's start-up LogBookEntry ("system name: 'lauv-noptilus-1' (0x001a)"), then
to the public IMC address table of the LSTS vehicles (`KNOWN_SYSTEMS`), then to "imc-0x001a".

Threading, and why: DUNE sends ~7,800 datagrams/s per vehicle at x10 (measured here; ~4,000 at
x5), three at x5 ~12,000/s. asyncio's datagram transport reads one datagram per selector wake-up
and calls back into Python for each: at this rate that is a select() + a callback per datagram on
the server's loop, competing with the API. A reader thread instead does blocking `recvfrom` on the
socket, drops on the header what is not used (a struct unpack and a set look-up, ~2 us), drops
PlanControlState/VehicleState whose payload bytes did not change (DUNE repeats them ~29/s),
decodes EstimatedState at most 5 times per second per system, turns what is left into plain dicts
and hands them to the loop in batches (`call_soon_threadsafe`, at most every 50 ms, at once for a
PlanControl reply). The loop then sees ~20 small updates/s per vehicle instead of thousands of
callbacks. Measured here (bench/imc_load.py, docs/imc.md; 2 shared cores at load 10): three
vehicles at x5, 12,200 datagrams/s, 99 % skipped on the header, 40 decoded/s, ~20 batches/s,
loop lag p50 0.4 ms / p99 10.6 ms, 0 kernel drops in 60 s; with the same flood read by an asyncio
DatagramProtocol on the loop instead, lag p99 23.7 ms / max 86 ms against 16.3 / 42 ms.

Nothing that comes in raises into the server: a malformed datagram is counted and dropped, a
send error is counted, a silent peer only ages its `last_heard_s`.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import random
import re
import socket
import struct
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import imcpy

log = logging.getLogger("pierside.imc")

HEADER = struct.Struct("<HHHdHBHB")  # sync, mgid, size, timestamp, src, src_ent, dst, dst_ent
SYNC = 0xFE54
BROADCAST = 0xFFFF
ID_ANNOUNCE, ID_HEARTBEAT, ID_ENTITY_LIST = 151, 150, 5
ID_ESTIMATED_STATE, ID_PLAN_CONTROL_STATE, ID_VEHICLE_STATE = 350, 560, 500
ID_PLAN_CONTROL, ID_FUEL_LEVEL, ID_LOGBOOK, ID_GPS_FIX, ID_ABORT = 559, 279, 103, 253, 550
ID_OPERATIONAL_LIMITS, ID_PLAN_DB = 504, 556
USED = frozenset({ID_ANNOUNCE, ID_ENTITY_LIST, ID_ESTIMATED_STATE, ID_PLAN_CONTROL_STATE, ID_VEHICLE_STATE,
                  ID_PLAN_CONTROL, ID_FUEL_LEVEL, ID_LOGBOOK, ID_GPS_FIX, ID_OPERATIONAL_LIMITS, ID_PLAN_DB})
DEDUPED = frozenset({ID_PLAN_CONTROL_STATE, ID_VEHICLE_STATE})  # repeated ~29/s unchanged
ESTIMATED_STATE_MIN_S = 0.2  # decode at most 5 EstimatedState per second per system
GPS_FIX_MIN_S = 1.0  # and one GpsFix a second (DUNE sends 10 a second)
THROTTLED = {ID_ESTIMATED_STATE: ESTIMATED_STATE_MIN_S, ID_GPS_FIX: GPS_FIX_MIN_S}
CLOCK_SAMPLE_EVERY_S = 1.0  # one (received, vehicle clock) sample a second per system
CLOCK_SAMPLES = 31  # the rate over the last 30 s
CLOCK_RATE_MIN_SPAN_S = 4.0  # a rate is said only over at least this much of our clock (4 intervals)
ABORT_RESEND_S = 0.5
ABORT_WORDS_WAIT_S = 1.0  # out of EXECUTING, its words ("got abort request ...") may come this much later
BATCH_S = 0.05
ANNOUNCE_EVERY_S = 10.0
HEARTBEAT_EVERY_S = 1.0
ENTITY_QUERY_EVERY_S = 5.0
RETRY_EVERY_S = 1.5
TAKEN_GRACE_S = 3.0  # a START seen executing (PlanControlState) this long after the last send has taken
EVENTS_KEPT = 20_000
RCVBUF_BYTES = 4 * 1024 * 1024
SO_TIMESTAMPNS = 35  # Linux: the kernel's receive time of each datagram (SCM_TIMESTAMPNS, a timespec)
_TIMESPEC = struct.Struct("qq")


def _kernel_time(ancdata: list[tuple[int, int, bytes]]) -> float | None:
    """The kernel's receive time (Unix s) in a recvmsg's ancillary data, when there."""
    for level, kind, data in ancdata:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(data) >= _TIMESPEC.size:
            sec, ns = _TIMESPEC.unpack_from(data)
            return sec + ns * 1e-9
    return None

# the public IMC addresses of the LSTS vehicles that DUNE ships configurations for (IMC_Addresses)
KNOWN_SYSTEMS = {
    0x0015: "lauv-seacon-1", 0x0016: "lauv-seacon-2", 0x0017: "lauv-seacon-3",
    0x001A: "lauv-noptilus-1", 0x001B: "lauv-noptilus-2", 0x001C: "lauv-noptilus-3",
    0x001E: "lauv-xplore-1", 0x001F: "lauv-xplore-2", 0x0020: "lauv-xplore-3", 0x0021: "lauv-xplore-4",
    0x0022: "lauv-xplore-5", 0x0024: "lauv-xplore-6", 0x0025: "lauv-xplore-7", 0x0026: "lauv-xplore-8",
}
_LOGBOOK_NAME = re.compile(r"system name: '([^']+)'")
_OP_MODES = {int(v): k for k, v in imcpy.VehicleState.OperationModeEnum.__members__.items()}
_PLAN_STATES = {int(v): k for k, v in imcpy.PlanControlState.StateEnum.__members__.items()}
_OUTCOMES = {int(v): k for k, v in imcpy.PlanControlState.LastPlanOutcomeEnum.__members__.items()}
_PC_TYPES = {int(v): k for k, v in imcpy.PlanControl.TypeEnum.__members__.items()}
_PC_OPS = {int(v): k for k, v in imcpy.PlanControl.OperationEnum.__members__.items()}
_DB_TYPES = {int(v): k for k, v in imcpy.PlanDB.TypeEnum.__members__.items()}
_DB_OPS = {int(v): k for k, v in imcpy.PlanDB.OperationEnum.__members__.items()}
EARTH_RADIUS_M = 6378137.0
LOOPBACK_HOSTS = frozenset({"127.0.0.1", "localhost", "::1"})


def parse_address(text: str) -> tuple[str, int]:
    """'127.0.0.1:6002' -> ('127.0.0.1', 6002). ValueError for anything else."""
    host, sep, port = text.strip().rpartition(":")
    if not sep or not host or not port.isdigit() or not (0 < int(port) < 65536):
        raise ValueError(f"not a host:port address: {text!r}")
    return host, int(port)


def is_loopback(host: str) -> bool:
    return host in LOOPBACK_HOSTS or host.startswith("127.")


def displace(lat_rad: float, lon_rad: float, x_north: float, y_east: float) -> tuple[float, float]:
    """EstimatedState's reference point plus its x (north) / y (east) offsets -> WGS84 (lat, lon) degrees.

    DUNE's WGS84::displace on the ellipsoid differs from this spherical step by centimetres over the
    few kilometres a vehicle strays from its reference (the reference moves with each GPS fix)."""
    lat = lat_rad + x_north / EARTH_RADIUS_M
    lon = lon_rad + y_east / (EARTH_RADIUS_M * math.cos(lat_rad))
    return math.degrees(lat), math.degrees(lon)


@dataclass
class PlanState:
    state: str = "BLOCKED"  # BLOCKED | READY | INITIALIZING | EXECUTING
    plan_id: str = ""
    man_id: str = ""
    progress: float | None = None  # percent, None when the vehicle says -1
    eta_s: float | None = None
    last_outcome: str = "NONE"  # NONE | SUCCESS | FAILURE


@dataclass
class GpsState:
    """The system's last GpsFix (decoded at most once a second)."""

    valid_pos: bool
    validity: int  # GpsFix validity bits (VALID_POS = 0x0004)
    fix_type: str  # STANDALONE | DIFFERENTIAL | DEAD_RECKONING | MANUAL_INPUT | SIMULATION
    satellites: int
    hdop: float | None  # None when the fix does not say it (validity without VALID_HDOP)
    hacc_m: float | None
    position: tuple[float, float] | None  # (lon, lat) degrees
    received: float  # time.monotonic()


@dataclass
class ImcSystemState:
    """What Pierside knows of one IMC system (by its id)."""

    imc_id: int
    name: str
    address: str
    last_heard: float  # time.monotonic() of the last datagram from it
    name_from: str = "table"  # announce | logbook | table | id
    sys_type: str | None = None
    position: tuple[float, float] | None = None  # (lon, lat) degrees
    depth_m: float | None = None
    altitude_m: float | None = None
    heading_deg: float | None = None
    speed_mps: float | None = None
    op_mode: str | None = None
    last_error: str | None = None
    plan: PlanState = field(default_factory=PlanState)
    plan_started_ts: float | None = None  # its clock when its PlanControlState first showed the current plan running
    entities: dict[str, int] | None = None  # label -> entity id (EntityList)
    fuel_pct: float | None = None
    fuel_confidence: float | None = None
    fuel_at: float | None = None  # time.monotonic() of the last FuelLevel
    gps: GpsState | None = None
    limits: dict[str, Any] | None = None  # its last OperationalLimits (`_to_dict`), when heard
    entity_query_at: float = -1e9
    # the vehicle's clock: the newest header timestamp heard and when (monotonic) it came
    clock_ts: float | None = None
    clock_at: float = 0.0
    clock_offset_s: float | None = None  # its clock minus ours when that datagram came
    clock_samples: deque[tuple[float, float]] = field(default_factory=lambda: deque(maxlen=CLOCK_SAMPLES))

    def last_heard_s(self, now: float | None = None) -> float:
        return max(0.0, (time.monotonic() if now is None else now) - self.last_heard)

    @property
    def clock_rate(self) -> float | None:
        """Its clock's seconds per second of ours: the median of the rates over each second of the
        last 30 (None until heard over CLOCK_RATE_MIN_SPAN_S). The median, because a DUNE just started
        (or starved of CPU) sends some messages late with their earlier stamps: measured here, the first
        second after a start at x10 ran 10.18, every later one 10.00, and a rate over the first 2 s
        10.09, over 30 s 10.006."""
        smp = list(self.clock_samples)
        if len(smp) < 5 or smp[-1][0] - smp[0][0] < CLOCK_RATE_MIN_SPAN_S:
            return None
        rates = sorted((b[1] - a[1]) / (b[0] - a[0]) for a, b in zip(smp, smp[1:], strict=False)
                       if b[0] > a[0])
        if not rates:
            return None
        mid = len(rates) // 2
        return rates[mid] if len(rates) % 2 else 0.5 * (rates[mid - 1] + rates[mid])

    def vehicle_now(self, now: float | None = None) -> float | None:
        """The vehicle's clock now (Unix seconds as it counts them): its newest timestamp, moved on by
        its rate (1 until measured) for the time since it came. None when nothing was heard."""
        if self.clock_ts is None:
            return None
        since = max(0.0, (time.monotonic() if now is None else now) - self.clock_at)
        return self.clock_ts + (self.clock_rate or 1.0) * since


@dataclass(frozen=True)
class LinkEvent:
    """Something a fleet follows: a plan state change, a PlanControl from the vehicle, a mode change."""

    seq: int
    imc_id: int
    kind: str  # plan_state | plan_control | vehicle_state
    wall: float  # the link's clock when it was received
    data: dict[str, Any]
    ts: float = 0.0  # the vehicle's clock: the header timestamp of the message that made it


@dataclass(frozen=True)
class CommandResult:
    ok: bool
    info: str  # the vehicle's own words (PlanControl info), or why there was no answer
    request_id: int
    attempts: int
    answered: bool
    vehicle_ts: float | None = None  # the answer's timestamp (the vehicle's clock), when it answered
    data: dict[str, Any] | None = None  # PlanDB: the answer (`_to_dict`); limits: the OperationalLimits read back


@dataclass(frozen=True)
class AbortResult:
    sent: int  # Abort messages sent
    taken: bool  # the vehicle said so (its words below) or left EXECUTING
    info: str
    vehicle_ts: float | None = None


class ImcLink:
    """One UDP socket to the configured IMC peers (see the module docstring)."""

    def __init__(self, bind: tuple[str, int], peers: list[tuple[str, int]], imc_id: int, name: str = "pierside",
                 clock: Callable[[], float] = time.time) -> None:
        self.bind = (bind[0], int(bind[1]))
        self.peers = [(h, int(p)) for h, p in peers]
        self.imc_id = int(imc_id)
        self.name = name
        self.clock = clock
        self.systems: dict[int, ImcSystemState] = {}
        self.stats: dict[str, int] = {k: 0 for k in (
            "datagrams", "not_peer", "malformed", "skipped", "deduped", "decoded", "own_echo", "batches",
            "sent", "send_errors", "announces_sent", "heartbeats_sent")}
        self._peer_set = {(socket.gethostbyname(h) if h == "localhost" else h, p) for h, p in self.peers}
        self._sock: socket.socket | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._tasks: list[asyncio.Task[None]] = []
        self._events: deque[LinkEvent] = deque(maxlen=EVENTS_KEPT)
        self._seq = 0
        self._pending: dict[tuple[int, int], asyncio.Future[tuple[bool, str, float]]] = {}
        self._db_pending: dict[tuple[int, str, int], asyncio.Future[tuple[dict[str, Any], float]]] = {}
        self._limits_waiters: dict[int, list[asyncio.Future[tuple[dict[str, Any], float]]]] = {}
        self._request_id = random.Random().randrange(1, 60000)
        self.commanded: set[int] = set()  # systems a plan was sent to (for the record)

    # -- lifecycle ------------------------------------------------------------------------------
    async def start(self) -> None:
        bad = [f"{h}:{p}" for h, p in [self.bind, *self.peers] if not is_loopback(h)]
        if bad:
            raise ValueError(f"IMC addresses must be on loopback here (127.0.0.1), not {', '.join(bad)}")
        self._loop = asyncio.get_running_loop()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        sock.bind(self.bind)
        sock.settimeout(0.2)  # the reader wakes up to see a close
        self._kernel_stamps = False
        if sys.platform.startswith("linux"):
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
                self._kernel_stamps = True
        self._sock = sock
        self._stop.clear()
        self._thread = threading.Thread(target=self._reader, name="imc-reader", daemon=True)
        self._thread.start()
        self._tasks = [asyncio.create_task(self._periodic(), name="imc-periodic")]
        log.info("IMC link on %s:%d (id 0x%04x), peers %s", *self.bind, self.imc_id,
                 ", ".join(f"{h}:{p}" for h, p in self.peers))

    async def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        self._tasks = []
        self._stop.set()
        if self._thread is not None:
            await asyncio.to_thread(self._thread.join, 2.0)
            self._thread = None
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        for fut in [*self._pending.values(), *self._db_pending.values(),
                    *(f for fs in self._limits_waiters.values() for f in fs)]:
            if not fut.done():
                fut.cancel()
        self._pending.clear()
        self._db_pending.clear()
        self._limits_waiters.clear()

    @property
    def running(self) -> bool:
        return self._sock is not None

    # -- the systems --------------------------------------------------------------------------
    def system_named(self, name: str) -> ImcSystemState | None:
        for s in self.systems.values():
            if s.name == name:
                return s
        return None

    def events_since(self, seq: int) -> list[LinkEvent]:
        """The link's events after `seq` (oldest first; the link keeps the last EVENTS_KEPT)."""
        out: list[LinkEvent] = []
        for e in reversed(self._events):  # the news is at the right end: O(news), not O(kept)
            if e.seq <= seq:
                break
            out.append(e)
        out.reverse()
        return out

    @property
    def last_seq(self) -> int:
        return self._seq

    # -- commands -----------------------------------------------------------------------------
    async def start_plan(self, system_name: str, spec: Any, *, deadline_s: float = 15.0) -> CommandResult:
        """PlanControl REQUEST START with `spec` (an imcpy PlanSpecification) as arg."""
        return await self._plan_command(system_name, imcpy.PlanControl.OperationEnum.START, spec.plan_id, spec,
                                        deadline_s)

    async def start_plan_by_id(self, system_name: str, plan_id: str, *, deadline_s: float = 15.0) -> CommandResult:
        """PlanControl REQUEST START naming a plan of the vehicle's own database (no arg): DUNE's Plan
        Engine loads it from its PlanDB (FAILURE "undefined plan" when it has none of that id)."""
        return await self._plan_command(system_name, imcpy.PlanControl.OperationEnum.START, plan_id, None,
                                        deadline_s)

    async def stop_plan(self, system_name: str, plan_id: str = "", *, deadline_s: float = 6.0) -> CommandResult:
        """PlanControl REQUEST STOP. A vehicle that answers FAILURE and is not running a plan (DUNE:
        "no plan is running, request ignored", e.g. to a re-sent STOP whose first answer was lost,
        or to a plan that had just ended) is stopped: ok."""
        res = await self._plan_command(system_name, imcpy.PlanControl.OperationEnum.STOP, plan_id, None,
                                       deadline_s)
        s = self.system_named(system_name)
        if not res.ok and res.answered and s is not None and s.plan.state not in ("INITIALIZING", "EXECUTING"):
            return replace(res, ok=True, info=f"not running ({res.info})")
        return res

    async def _plan_command(self, system_name: str, op: Any, plan_id: str, arg: Any,
                            deadline_s: float) -> CommandResult:
        sysinfo = self.system_named(system_name)
        self._request_id = self._request_id % 65535 + 1
        rid = self._request_id
        if sysinfo is None or self._loop is None:
            return CommandResult(False, f"{system_name} is not heard", rid, 0, False)
        msg = imcpy.PlanControl()
        msg.type = imcpy.PlanControl.TypeEnum.REQUEST
        msg.op = op
        msg.request_id = rid
        msg.plan_id = plan_id
        msg.flags = 0
        if arg is not None:
            msg.arg = arg
        key = (sysinfo.imc_id, rid)
        fut: asyncio.Future[tuple[bool, str, float]] = self._loop.create_future()
        self._pending[key] = fut
        self.commanded.add(sysinfo.imc_id)
        end = time.monotonic() + deadline_s
        attempts = 0
        sent_at = time.monotonic()
        try:
            while True:
                # a START the vehicle already runs (its PlanControlState names the plan) is not sent
                # again: DUNE restarts a plan on every START, and a busy DUNE answers late
                taken = op == imcpy.PlanControl.OperationEnum.START and attempts > 0 and \
                    sysinfo.plan.plan_id == plan_id and sysinfo.plan.state in ("INITIALIZING", "EXECUTING")
                if not taken:
                    attempts += 1
                    sent_at = time.monotonic()
                    self._send(msg, sysinfo.imc_id, sysinfo.address)
                left = end - time.monotonic()
                if left <= 0:
                    break
                try:
                    ok, info, ts = await asyncio.wait_for(asyncio.shield(fut), min(RETRY_EVERY_S, left))
                    return CommandResult(ok, info, rid, attempts, True, ts)
                except TimeoutError:
                    if taken and time.monotonic() - sent_at > TAKEN_GRACE_S:
                        # the vehicle runs the plan (its PlanControlState says so) but its SUCCESS
                        # was lost or is late: it has the plan, waiting out the deadline would
                        # fail a dispatch that took (and leave the vehicle running it unowned)
                        return CommandResult(True, f"executing {plan_id} (PlanControlState; the SUCCESS "
                                                   "did not come)", rid, attempts, True, sysinfo.plan_started_ts)
                    if time.monotonic() >= end:
                        break
        finally:
            self._pending.pop(key, None)
        return CommandResult(False, f"no answer from {system_name} in {deadline_s:g} s ({attempts} tries)",
                             rid, attempts, False)

    async def plan_db(self, system_name: str, op: str, plan_id: str, spec: Any = None, *,
                      deadline_s: float = 5.0) -> CommandResult:
        """PlanDB REQUEST `op` (SET with `spec`, an imcpy PlanSpecification; GET, GET_INFO, DEL) for
        `plan_id`, re-sent every RETRY_EVERY_S with the same request id until the vehicle's SUCCESS or
        FAILURE to it (its IN_PROGRESS is no answer), or the deadline. `data` is the answer: its
        `info`, and for SET / GET_INFO the `md5` DUNE computed, for GET the plan's serialized fields
        (`spec_fields`)."""
        sysinfo = self.system_named(system_name)
        self._request_id = self._request_id % 65535 + 1
        rid = self._request_id
        if sysinfo is None or self._loop is None:
            return CommandResult(False, f"{system_name} is not heard", rid, 0, False)
        msg = imcpy.PlanDB()
        msg.type = imcpy.PlanDB.TypeEnum.REQUEST
        msg.op = imcpy.PlanDB.OperationEnum.__members__[op]
        msg.request_id = rid
        msg.plan_id = plan_id
        if spec is not None:
            msg.arg = spec
        key = (sysinfo.imc_id, op, rid)
        fut: asyncio.Future[tuple[dict[str, Any], float]] = self._loop.create_future()
        self._db_pending[key] = fut
        self.commanded.add(sysinfo.imc_id)
        end = time.monotonic() + deadline_s
        attempts = 0
        try:
            while True:
                attempts += 1
                self._send(msg, sysinfo.imc_id, sysinfo.address)
                left = end - time.monotonic()
                if left <= 0:
                    break
                try:
                    d, ts = await asyncio.wait_for(asyncio.shield(fut), min(RETRY_EVERY_S, left))
                    return CommandResult(d["type"] == "SUCCESS", d["info"], rid, attempts, True, ts, d)
                except TimeoutError:
                    if time.monotonic() >= end:
                        break
        finally:
            self._db_pending.pop(key, None)
        return CommandResult(False, f"no PlanDB answer from {system_name} in {deadline_s:g} s ({attempts} tries)",
                             rid, attempts, False)

    async def read_limits(self, system_name: str, *, deadline_s: float = 5.0) -> CommandResult:
        """GetOperationalLimits, re-sent every RETRY_EVERY_S until the vehicle's OperationalLimits
        (DUNE's Monitors.OperationalLimits answers with the limits it holds), or the deadline."""
        return await self._limits(system_name, None, deadline_s)

    async def set_limits(self, system_name: str, limits: Any, *, deadline_s: float = 5.0) -> CommandResult:
        """`limits` (an imcpy OperationalLimits) then GetOperationalLimits, both re-sent every
        RETRY_EVERY_S until an OperationalLimits from the vehicle says back exactly what was sent (its
        serialized fields, as NEPTUS compares their MD5), or the deadline. ok False with the last one
        read back in `data` when it never matched."""
        return await self._limits(system_name, limits, deadline_s)

    async def _limits(self, system_name: str, limits: Any, deadline_s: float) -> CommandResult:
        sysinfo = self.system_named(system_name)
        if sysinfo is None or self._loop is None:
            return CommandResult(False, f"{system_name} is not heard", 0, 0, False)
        want = bytes(limits.serialize_fields()) if limits is not None else None
        waiters = self._limits_waiters.setdefault(sysinfo.imc_id, [])
        self.commanded.add(sysinfo.imc_id)
        end = time.monotonic() + deadline_s
        attempts = 0
        last: tuple[dict[str, Any], float] | None = None
        while time.monotonic() < end:
            attempts += 1
            if limits is not None:
                self._send(limits, sysinfo.imc_id, sysinfo.address)
            fut: asyncio.Future[tuple[dict[str, Any], float]] = self._loop.create_future()
            waiters.append(fut)
            self._send(imcpy.GetOperationalLimits(), sysinfo.imc_id, sysinfo.address)
            step_end = min(end, time.monotonic() + RETRY_EVERY_S)
            try:
                while True:  # the vehicle's OperationalLimits until this step's end: any, or ours
                    left = step_end - time.monotonic()
                    if left <= 0:
                        break
                    try:
                        last = await asyncio.wait_for(asyncio.shield(fut), left)
                    except TimeoutError:
                        break
                    if want is None or last[0]["fields"] == want:
                        return CommandResult(True, "read back" if want is not None else "read", 0, attempts, True,
                                             last[1], last[0])
                    fut = self._loop.create_future()  # an older one, or another console's: wait on
                    waiters.append(fut)
            finally:
                if fut in waiters:
                    waiters.remove(fut)
        if last is not None:
            return CommandResult(False, f"{system_name} holds other operational limits than those sent "
                                        f"({attempts} tries in {deadline_s:g} s)", 0, attempts, True, last[1], last[0])
        return CommandResult(False, f"no OperationalLimits from {system_name} in {deadline_s:g} s ({attempts} "
                                    "GetOperationalLimits)", 0, attempts, False)

    async def abort(self, system_name: str, *, deadline_s: float = 5.0) -> AbortResult:
        """IMC `Abort` to the system: the emergency. DUNE stops the plan at once (PlanControl FAILURE
        "got abort request from ..." to the plan's START, PlanControlState BLOCKED then READY with
        outcome FAILURE), goes to ERROR then SERVICE and surfaces (measured: 2 m to the surface in 35 s
        of its clock). Abort has no answer of its own: it is re-sent every ABORT_RESEND_S until the
        vehicle's words say it took it (a VehicleState or PlanControl naming the abort) or it is seen
        out of EXECUTING, or the deadline."""
        s = self.system_named(system_name)
        if s is None or self._loop is None:
            return AbortResult(0, False, f"{system_name} is not heard")
        since = self._seq
        was_running = s.plan.state in ("INITIALIZING", "EXECUTING")
        self.commanded.add(s.imc_id)
        end = time.monotonic() + deadline_s
        sent = 0
        left_at: float | None = None  # when it was seen out of EXECUTING (its words may come a moment later)
        while True:
            if left_at is None and self._send(imcpy.Abort(), s.imc_id, s.address):
                sent += 1
            step_end = min(end, time.monotonic() + ABORT_RESEND_S)
            while time.monotonic() < step_end:
                await asyncio.sleep(0.05)
                for ev in self.events_since(since):
                    if ev.imc_id != s.imc_id:
                        continue
                    words = ev.data.get("last_error") or ev.data.get("info") or ""
                    if "abort" in words.lower():
                        return AbortResult(sent, True, words, ev.ts)
                if left_at is None and was_running and s.plan.state not in ("INITIALIZING", "EXECUTING"):
                    left_at = time.monotonic()
                if left_at is not None and time.monotonic() - left_at > ABORT_WORDS_WAIT_S:
                    return AbortResult(sent, True, f"left EXECUTING (PlanControlState {s.plan.state})", s.clock_ts)
            if time.monotonic() >= end:
                break
        if left_at is not None:
            return AbortResult(sent, True, f"left EXECUTING (PlanControlState {s.plan.state})", s.clock_ts)
        why = "its words did not come" if sent else "it could not be sent"
        return AbortResult(sent, False, f"no sign that {system_name} took the Abort in {deadline_s:g} s "
                                        f"({sent} sent; {why})")

    # -- sending --------------------------------------------------------------------------------
    def _send(self, msg: Any, dst: int, address: str | tuple[str, int]) -> bool:
        sock = self._sock
        if sock is None:
            return False
        addr = parse_address(address) if isinstance(address, str) else address
        if addr not in self._peer_set:  # only ever to a configured peer
            return False
        try:
            msg.src = self.imc_id
            msg.src_ent = 0xFF
            msg.dst = dst
            msg.dst_ent = 0xFF
            msg.timestamp = self.clock()
            sock.sendto(bytes(imcpy.Packet.serialize(msg)), addr)
            self.stats["sent"] += 1
            return True
        except (OSError, RuntimeError, ValueError) as e:
            self.stats["send_errors"] += 1
            log.debug("IMC send to %s failed: %s", addr, e)
            return False

    def send_announce(self) -> None:
        a = imcpy.Announce()
        a.sys_name = self.name
        a.sys_type = imcpy.SystemType.CCU
        a.owner = BROADCAST
        a.lat = a.lon = 0.0
        a.height = 0.0
        a.services = f"imc+udp://{self.bind[0]}:{self.bind[1]}/;imc+info://0.0.0.0/version/5.4.x"
        for p in self.peers:
            if self._send(a, BROADCAST, p):
                self.stats["announces_sent"] += 1

    def send_heartbeat(self) -> None:
        for p in self.peers:
            dst = next((s.imc_id for s in self.systems.values() if s.address == f"{p[0]}:{p[1]}"), BROADCAST)
            if self._send(imcpy.Heartbeat(), dst, p):
                self.stats["heartbeats_sent"] += 1

    def query_entities(self, sysinfo: ImcSystemState) -> None:
        q = imcpy.EntityList()
        q.op = imcpy.EntityList.OperationEnum.QUERY
        sysinfo.entity_query_at = time.monotonic()
        self._send(q, sysinfo.imc_id, sysinfo.address)

    async def _periodic(self) -> None:
        next_announce = next_beat = time.monotonic()
        while True:
            now = time.monotonic()
            try:
                if now >= next_announce:
                    self.send_announce()
                    next_announce = now + ANNOUNCE_EVERY_S
                if now >= next_beat:
                    self.send_heartbeat()
                    next_beat += HEARTBEAT_EVERY_S
                    if next_beat < now:
                        next_beat = now + HEARTBEAT_EVERY_S
                    for s in list(self.systems.values()):
                        if s.entities is None and now - s.entity_query_at >= ENTITY_QUERY_EVERY_S \
                                and s.last_heard_s(now) < ENTITY_QUERY_EVERY_S:
                            self.query_entities(s)
            except Exception:  # never let a send kill the beat
                log.exception("IMC periodic send failed")
            await asyncio.sleep(max(0.01, min(next_beat, next_announce) - time.monotonic()))

    # -- the reader thread ------------------------------------------------------------------------
    def _reader(self) -> None:
        sock = self._sock
        assert sock is not None and self._loop is not None
        loop = self._loop
        peers = self._peer_set
        own = self.imc_id
        used = USED
        unpack = HEADER.unpack_from
        stats = self.stats
        last_payload: dict[tuple[int, int], bytes] = {}
        last_es: dict[int, float] = {}
        # src -> (address, received, newest ts, its datagram's ancillary data (the kernel's stamp, read on
        # the loop once a batch), when it was read (monotonic))
        heard: dict[int, tuple[str, float, float, Any, float]] = {}
        batch: list[tuple[int, int, float, float, dict[str, Any]]] = []
        last_flush = time.monotonic()
        stamps = self._kernel_stamps
        anc: list[tuple[int, int, bytes]] = []
        while not self._stop.is_set():
            try:
                if stamps:
                    data, anc, _flags, addr = sock.recvmsg(65535, 64)
                else:
                    data, addr = sock.recvfrom(65535)
            except TimeoutError:
                data, addr = b"", None
            except OSError:
                if self._stop.is_set():
                    break
                time.sleep(0.05)
                continue
            now = time.monotonic()
            urgent = False
            if addr is not None:
                stats["datagrams"] += 1
                if addr not in peers:
                    stats["not_peer"] += 1
                elif len(data) < 22:
                    stats["malformed"] += 1
                else:
                    sync, mgid, size, ts, src, _se, _dst, _de = unpack(data)
                    if sync != SYNC or size + 22 != len(data):
                        stats["malformed"] += 1
                    elif src == own:
                        stats["own_echo"] += 1
                    else:
                        prev = heard.get(src)
                        if prev is None or ts >= prev[2]:
                            heard[src] = (f"{addr[0]}:{addr[1]}", now, ts, anc if stamps else None, now)
                        else:  # an older stamp (a relayed or echoed message) never moves the clock back
                            heard[src] = (prev[0], now, prev[2], prev[3], prev[4])
                        if mgid not in used:
                            stats["skipped"] += 1
                        else:
                            item = self._filter_decode(mgid, src, data, now, last_payload, last_es)
                            if item is not None:
                                batch.append((src, mgid, self.clock(), ts, item))
                                urgent = mgid == ID_PLAN_CONTROL
            if (batch or heard) and (urgent or now - last_flush >= BATCH_S):
                try:
                    loop.call_soon_threadsafe(self._apply, batch, heard)
                except RuntimeError:  # the loop is closed: nothing to hand to
                    break
                stats["batches"] += 1
                batch, heard, last_flush = [], {}, now

    def _filter_decode(self, mgid: int, src: int, data: bytes, now: float,
                       last_payload: dict[tuple[int, int], bytes], last_es: dict[int, float]) -> dict[str, Any] | None:
        """In the reader thread: skip repeats, decode the rest into a plain dict (None: nothing new)."""
        stats = self.stats
        if mgid in DEDUPED:
            payload = data[20:-2]
            if last_payload.get((src, mgid)) == payload:
                stats["deduped"] += 1
                return None
            last_payload[(src, mgid)] = payload
        elif mgid in THROTTLED:
            key = (src << 16) | mgid
            if now - last_es.get(key, -1e9) < THROTTLED[mgid]:
                stats["deduped"] += 1
                return None
            last_es[key] = now
        try:
            m = imcpy.Packet.deserialize(data)
            out = _to_dict(mgid, m)
        except Exception:  # a datagram imcpy cannot read is dropped, never raised
            stats["malformed"] += 1
            return None
        stats["decoded"] += 1
        return out

    # -- on the loop ------------------------------------------------------------------------------
    def _apply(self, batch: list[tuple[int, int, float, float, dict[str, Any]]],
               heard: dict[int, tuple[str, float, float, Any, float]]) -> None:
        try:
            mono, wall, unix = time.monotonic(), self.clock(), time.time()
            for src, (addr, at, ts, anc, ts_at) in heard.items():
                s = self.systems.get(src)
                if s is None:
                    name, origin = (KNOWN_SYSTEMS[src], "table") if src in KNOWN_SYSTEMS else (f"imc-0x{src:04x}", "id")
                    s = self.systems[src] = ImcSystemState(imc_id=src, name=name, address=addr, last_heard=at,
                                                           name_from=origin)
                s.address, s.last_heard = addr, max(s.last_heard, at)
                came = _kernel_time(anc) if anc else None
                if came is not None:  # the kernel's time it came, on our monotonic clock
                    ts_at = min(ts_at, mono - (unix - came))
                self._clock(s, ts, ts_at, mono, wall)
            for src, mgid, wall_at, ts, d in batch:
                s = self.systems.get(src)
                if s is not None:
                    self._fold(s, mgid, wall_at, d, ts)
        except Exception:  # a bug here must not take the loop's callback machinery down
            log.exception("IMC update failed")

    @staticmethod
    def _clock(s: ImcSystemState, ts: float, at: float, mono: float, wall: float) -> None:
        """The vehicle's clock from its newest stamp `ts`, received at `at` (monotonic)."""
        if not (math.isfinite(ts) and ts > 0) or (s.clock_ts is not None and ts < s.clock_ts):
            return
        s.clock_ts, s.clock_at = ts, at
        s.clock_offset_s = ts - (wall - (mono - at))  # our clock when it came
        if not s.clock_samples or at - s.clock_samples[-1][0] >= CLOCK_SAMPLE_EVERY_S:
            s.clock_samples.append((at, ts))

    def _event(self, s: ImcSystemState, kind: str, wall: float, data: dict[str, Any], ts: float = 0.0) -> None:
        self._seq += 1
        self._events.append(LinkEvent(self._seq, s.imc_id, kind, wall, data, ts))

    def _fold(self, s: ImcSystemState, mgid: int, wall: float, d: dict[str, Any], ts: float = 0.0) -> None:
        if mgid == ID_ESTIMATED_STATE:
            lat, lon = displace(d["lat"], d["lon"], d["x"], d["y"])
            s.position = (round(lon, 7), round(lat, 7))
            s.depth_m = round(d["depth"], 2)
            s.altitude_m = round(d["alt"], 2) if d["alt"] >= 0 else None
            s.heading_deg = round(math.degrees(d["psi"]) % 360.0, 1)
            s.speed_mps = round(math.hypot(d["vx"], d["vy"]), 3)
        elif mgid == ID_PLAN_CONTROL_STATE:
            p = PlanState(state=d["state"], plan_id=d["plan_id"], man_id=d["man_id"],
                          progress=d["progress"] if d["progress"] >= 0 else None,
                          eta_s=float(d["eta"]) if d["eta"] >= 0 else None, last_outcome=d["outcome"])
            old = s.plan
            s.plan = p
            running = ("INITIALIZING", "EXECUTING")
            if p.state in running and (old.state not in running or old.plan_id != p.plan_id):
                s.plan_started_ts = ts
            if (old.state, old.plan_id, old.man_id, old.last_outcome) != (p.state, p.plan_id, p.man_id, p.last_outcome):
                self._event(s, "plan_state", wall, {"state": p.state, "plan_id": p.plan_id, "man_id": p.man_id,
                                                    "outcome": p.last_outcome}, ts)
        elif mgid == ID_VEHICLE_STATE:
            old_mode, old_err = s.op_mode, s.last_error
            s.op_mode, s.last_error = d["op_mode"], d["last_error"] or None
            if (old_mode, old_err) != (s.op_mode, s.last_error):
                self._event(s, "vehicle_state", wall, {"op_mode": s.op_mode, "last_error": s.last_error}, ts)
        elif mgid == ID_PLAN_CONTROL:
            if d["type"] in ("SUCCESS", "FAILURE"):
                fut = self._pending.get((s.imc_id, d["request_id"]))
                if fut is not None and not fut.done():
                    fut.set_result((d["type"] == "SUCCESS", d["info"], ts))
            if d["type"] != "REQUEST":
                self._event(s, "plan_control", wall, d, ts)
        elif mgid == ID_PLAN_DB:
            if d["type"] in ("SUCCESS", "FAILURE"):
                fut = self._db_pending.get((s.imc_id, d["op"], d["request_id"]))
                if fut is not None and not fut.done():
                    fut.set_result((d, ts))
        elif mgid == ID_OPERATIONAL_LIMITS:
            s.limits = d
            waiting = self._limits_waiters.get(s.imc_id, [])
            for fut in waiting:
                if not fut.done():
                    fut.set_result((d, ts))
            waiting.clear()  # in place: a `_limits` under way holds this list
        elif mgid == ID_ENTITY_LIST:
            if d["op"] == "REPORT":
                s.entities = d["entities"]
        elif mgid == ID_FUEL_LEVEL:
            s.fuel_pct, s.fuel_confidence = round(d["value"], 2), round(d["confidence"], 2)
            s.fuel_at = time.monotonic()
        elif mgid == ID_GPS_FIX:
            v = d["validity"]
            pos = (round(math.degrees(d["lon"]), 7), round(math.degrees(d["lat"]), 7)) if v & 0x0004 else None
            s.gps = GpsState(valid_pos=bool(v & 0x0004), validity=v, fix_type=d["type"], satellites=d["satellites"],
                             hdop=round(d["hdop"], 2) if v & 0x0080 else None,
                             hacc_m=round(d["hacc"], 2) if v & 0x0020 else None, position=pos,
                             received=time.monotonic())
        elif mgid == ID_ANNOUNCE:
            if d["sys_name"]:
                s.name, s.name_from = d["sys_name"], "announce"
            s.sys_type = d["sys_type"]
        elif mgid == ID_LOGBOOK:
            m = _LOGBOOK_NAME.search(d["text"])
            if m and s.name_from != "announce":
                s.name, s.name_from = m.group(1), "logbook"

    # -- for the bench and the API ----------------------------------------------------------------
    def receive_queue(self) -> dict[str, int] | None:
        """The kernel's view of our socket: bytes waiting (rx_queue) and datagrams dropped (/proc/net/udp)."""
        port = f"{self.bind[1]:04X}"
        try:
            with open("/proc/net/udp") as fh:
                for line in fh.readlines()[1:]:
                    f = line.split()
                    if f[1].endswith(":" + port):
                        return {"rx_queue_bytes": int(f[4].split(":")[1], 16), "drops": int(f[-1])}
        except (OSError, IndexError, ValueError):
            return None
        return None


def _to_dict(mgid: int, m: Any) -> dict[str, Any]:
    """An imcpy message -> the plain fields Pierside uses (in the reader thread)."""
    if mgid == ID_ESTIMATED_STATE:
        return {"lat": m.lat, "lon": m.lon, "x": m.x, "y": m.y, "depth": m.depth, "alt": m.alt, "psi": m.psi,
                "vx": m.vx, "vy": m.vy}
    if mgid == ID_PLAN_CONTROL_STATE:
        return {"state": _PLAN_STATES.get(int(m.state), str(int(m.state))), "plan_id": m.plan_id, "man_id": m.man_id,
                "progress": float(m.plan_progress), "eta": float(m.plan_eta),
                "outcome": _OUTCOMES.get(int(m.last_outcome), "NONE")}
    if mgid == ID_VEHICLE_STATE:
        return {"op_mode": _OP_MODES.get(int(m.op_mode), str(int(m.op_mode))), "last_error": m.last_error}
    if mgid == ID_PLAN_CONTROL:
        return {"type": _PC_TYPES.get(int(m.type), str(int(m.type))), "op": _PC_OPS.get(int(m.op), str(int(m.op))),
                "request_id": int(m.request_id), "plan_id": m.plan_id, "info": m.info}
    if mgid == ID_ENTITY_LIST:
        ents: dict[str, int] = {}
        for part in m.list.split(";"):
            label, sep, num = part.rpartition("=")
            if sep and num.strip().isdigit():
                ents[label.strip()] = int(num)
        return {"op": "QUERY" if int(m.op) == int(imcpy.EntityList.OperationEnum.QUERY) else
                ("REPORT" if int(m.op) == int(imcpy.EntityList.OperationEnum.REPORT) else "RELOAD"),
                "entities": ents}
    if mgid == ID_FUEL_LEVEL:
        return {"value": float(m.value), "confidence": float(m.confidence)}
    if mgid == ID_GPS_FIX:
        return {"validity": int(m.validity), "type": m.type.name, "satellites": int(m.satellites),
                "hdop": float(m.hdop), "hacc": float(m.hacc), "lat": float(m.lat), "lon": float(m.lon)}
    if mgid == ID_ANNOUNCE:
        return {"sys_name": m.sys_name, "sys_type": m.sys_type.name}
    if mgid == ID_LOGBOOK:
        return {"text": m.text, "context": m.context}
    if mgid == ID_OPERATIONAL_LIMITS:
        return {"mask": int(m.mask), "max_depth": float(m.max_depth), "min_altitude": float(m.min_altitude),
                "max_altitude": float(m.max_altitude), "min_speed": float(m.min_speed),
                "max_speed": float(m.max_speed), "max_vrate": float(m.max_vrate), "lat": float(m.lat),
                "lon": float(m.lon), "orientation": float(m.orientation), "width": float(m.width),
                "length": float(m.length), "fields": bytes(m.serialize_fields())}
    if mgid == ID_PLAN_DB:
        arg = m.arg
        name = arg.msg_name if arg is not None else None
        return {"type": _DB_TYPES.get(int(m.type), str(int(m.type))), "op": _DB_OPS.get(int(m.op), str(int(m.op))),
                "request_id": int(m.request_id), "plan_id": m.plan_id, "info": m.info, "arg": name,
                "md5": bytes(arg.md5).hex() if name == "PlanDBInformation" else None,
                "spec_fields": bytes(arg.serialize_fields()) if name == "PlanSpecification" else None}
    raise ValueError(f"unused message id {mgid}")
