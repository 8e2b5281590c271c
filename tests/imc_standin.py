"""An IMC vehicle stand-in for the tests: answers over loopback UDP as DUNE does (imcpy messages).

It sends from the port it listens on (as DUNE does) to its peers: EstimatedState (10 Hz: a fixed
reference lat/lon plus x north / y east offsets, as DUNE), PlanControlState (10 Hz), VehicleState
(5 Hz), GpsFix (2 Hz; `gps_valid`, `satellites`), an EntityList at start and on QUERY, optionally
Announce and FuelLevel (1 Hz), and unused messages (a flood of ServoPosition-like noise the link must
skip). Every message is stamped with the vehicle's own clock, which runs `clock_rate` times ours
(default `mult`, as a DUNE at --mult does) from `clock_offset_s` off ours at start. PlanControl START loads the plan ("plan
loaded", or FAILURE with `refuse` words, or no answer with `answer=False`) and runs its maneuvers
in order with simple kinematics: straight lines at the maneuver's speed (Goto, ScheduledGoto,
FollowPath points), loiter / station-keeping durations after the run to the point, a PopUp of
`popup_s`, all sped up by `mult`; "plan completed" at the end. `fail_at` aborts the plan at that
maneuver with `fail_words` (op mode ERROR, outcome FAILURE) as DUNE does. STOP stops it. A plan
database as DUNE's (PlanDB SET stores a PlanSpecification and answers IN_PROGRESS then SUCCESS with
the md5 of its fields, GET answers it, GET_INFO its md5, DEL removes it; FAILURE "undefined plan"
for an unknown id; `db_answer=False`: no answer, `db_refuse`: FAILURE in those words), and START
with no arg runs the plan of that id from it (FAILURE "undefined plan" when there is none).
OperationalLimits are kept and said back on GetOperationalLimits (`limits_answer=False`: no
answer; `limits_skew`: said back with max depth that much off, as a vehicle that does not keep them
would). `Abort`
does what DUNE does (measured): PlanControl FAILURE "got abort request from ..." to a running plan's
START, op mode ERROR then SERVICE, outcome FAILURE, and the vehicle surfaces.

Faults (seeded): `drop` (probability a datagram in or out is lost), `duplicate`, `reorder` (a
datagram is held back and sent after the next one); `silent = True` stops it sending and hearing.
Only ever binds 127.0.0.1, on a free port.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import random
import socket
import threading
import time
from collections import Counter
from typing import Any

import imcpy

from pierside.models.mission import Mission

R = 6378137.0
NOISE_ID = 281  # ServoPosition: DUNE's most frequent message, never used by Pierside


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class VehicleStandIn:
    def __init__(self, name: str, imc_id: int, peers: list[tuple[str, int]], *, lat: float = 41.186,
                 lon: float = -8.704, mult: float = 10.0, seed: int = 1, announce: bool = True,
                 entities: tuple[str, ...] = ("Daemon", "Attitude", "Path Control", "Sidescan"),
                 answer: bool = True, refuse: str | None = None, fail_at: int | None = None,
                 fail_words: str = "Attitude: no valid altitude measurements", popup_s: float = 30.0,
                 noise_per_s: float = 200.0, port: int | None = None, fuel_pct: float | None = None,
                 answer_delay_s: float = 0.0, clock_rate: float | None = None, clock_offset_s: float = 0.0,
                 gps_valid: bool = True, satellites: int = 9, mode: str = "SERVICE", db_answer: bool = True,
                 db_refuse: str | None = None, limits_answer: bool = True, limits_skew: float = 0.0) -> None:
        assert all(h == "127.0.0.1" for h, _ in peers), "loopback only"
        self.name, self.imc_id, self.peers = name, imc_id, list(peers)
        self.mult, self.announce, self.entities = mult, announce, entities
        self.answer, self.refuse, self.fail_at, self.fail_words = answer, refuse, fail_at, fail_words
        self.popup_s, self.noise_per_s = popup_s, noise_per_s
        self.fuel_pct = fuel_pct  # FuelLevel at 1 Hz when set (DUNE's Xplore simulation sends none)
        self.answer_delay_s = answer_delay_s  # a busy DUNE: runs the plan at once, says SUCCESS this much later
        self.starts_run = 0  # STARTs that (re)started the plan, as DUNE restarts it on each
        self.clock_rate = float(mult if clock_rate is None else clock_rate)
        self.clock_offset_s = float(clock_offset_s)
        self._clock0 = (time.time(), time.monotonic())
        self.gps_valid, self.satellites = gps_valid, satellites
        self.aborts = 0
        self.db_answer, self.db_refuse = db_answer, db_refuse
        self.limits_answer, self.limits_skew = limits_answer, limits_skew
        self.db: dict[str, Any] = {}  # plan id -> PlanSpecification, its plan database
        self.db_requests: list[tuple[str, int, str]] = []  # (op, request_id, plan_id) of every PlanDB REQUEST
        self.limits = imcpy.OperationalLimits()  # what it holds (none set, as DUNE's stock AUV but max depth)
        self.limits.mask, self.limits.max_depth = int(imcpy.OpLimitsMask.MAX_DEPTH), 50.0
        self.specs: list[tuple[float, Any]] = []  # (its clock, the PlanSpecification) of every START run
        self.man_log: list[tuple[float, str]] = []  # (its clock, maneuver id or "completed") as it ran them
        self.answer_start: Any = None  # the PlanControl START being run (its answers go to its sender)
        self.rng = random.Random(seed)
        # the faults of the messages added later (GpsFix) draw from their own stream, so a seed gives the
        # older messages the same losses it always gave them
        self.rng_extra = random.Random(seed + 7919)
        self.drop = self.duplicate = self.reorder = 0.0
        self.silent = False
        self.port = port or free_udp_port()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", self.port))
        self.sock.settimeout(0.01)
        self.ref = (math.radians(lat), math.radians(lon))
        self.x = self.y = 0.0  # north, east offsets (m)
        self.depth = 0.0
        self.psi = 0.0
        self.speed = 0.0
        self.state, self.plan_id, self.man_id, self.outcome = "READY", "", "", "NONE"
        self.op_mode, self.last_error = mode, ""
        self.mans: list[Any] = []
        self.mi = 0
        self.man_left_s = 0.0
        self.received: Counter[str] = Counter()
        self.requests: list[tuple[str, int, str]] = []  # (op, request_id, plan_id) of every PlanControl REQUEST
        self.request_dst: list[int] = []
        self._held: bytes | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"standin-{name}", daemon=True)

    @property
    def address(self) -> tuple[str, int]:
        return ("127.0.0.1", self.port)

    def start(self) -> VehicleStandIn:
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()

    def position(self) -> tuple[float, float]:
        lat = self.ref[0] + self.x / R
        lon = self.ref[1] + self.y / (R * math.cos(self.ref[0]))
        return math.degrees(lon), math.degrees(lat)

    def vclock(self) -> float:
        """The vehicle's clock now (what it stamps its messages with)."""
        wall0, mono0 = self._clock0
        return wall0 + self.clock_offset_s + self.clock_rate * (time.monotonic() - mono0)

    # -- sending ----------------------------------------------------------------------------------
    def _send(self, msg: Any, dst: int = 0xFFFF, rng: random.Random | None = None) -> None:
        if self.silent:
            return
        msg.src, msg.src_ent, msg.dst, msg.dst_ent = self.imc_id, 0, dst, 0xFF
        msg.timestamp = self.vclock()
        self._send_raw(bytes(imcpy.Packet.serialize(msg)), rng)

    def _send_raw(self, data: bytes, rng: random.Random | None = None) -> None:
        rng = rng or self.rng
        if self.drop and rng.random() < self.drop:
            return
        copies = 2 if self.duplicate and rng.random() < self.duplicate else 1
        if self.reorder and self._held is None and rng.random() < self.reorder:
            self._held = data
            return
        for _ in range(copies):
            for p in self.peers:
                with contextlib.suppress(OSError):
                    self.sock.sendto(data, p)
        if self._held is not None:
            held, self._held = self._held, None
            for p in self.peers:
                with contextlib.suppress(OSError):
                    self.sock.sendto(held, p)

    def _plan_reply(self, req: Any, ok: bool, info: str) -> None:
        r = imcpy.PlanControl()
        r.type = imcpy.PlanControl.TypeEnum.SUCCESS if ok else imcpy.PlanControl.TypeEnum.FAILURE
        r.op, r.request_id, r.plan_id, r.info = req.op, req.request_id, req.plan_id, info
        self._send(r, req.src)

    def _telemetry(self, k: int) -> None:
        e = imcpy.EstimatedState()
        e.lat, e.lon = self.ref
        e.x, e.y, e.z, e.depth, e.alt = self.x, self.y, self.depth, self.depth, 20.0
        e.psi = self.psi
        e.vx, e.vy = self.speed * math.cos(self.psi), self.speed * math.sin(self.psi)
        self._send(e)
        s = imcpy.PlanControlState()
        s.state = getattr(imcpy.PlanControlState.StateEnum, self.state)
        s.plan_id, s.man_id = self.plan_id, self.man_id
        s.plan_progress = -1.0 if self.state != "EXECUTING" else 100.0 * self.mi / max(1, len(self.mans))
        s.plan_eta, s.man_eta = -1, -1
        s.last_outcome = getattr(imcpy.PlanControlState.LastPlanOutcomeEnum, self.outcome)
        self._send(s)
        if k % 2 == 0:
            v = imcpy.VehicleState()
            v.op_mode = getattr(imcpy.VehicleState.OperationModeEnum, self.op_mode)
            v.last_error = self.last_error
            self._send(v)
        if k % 5 == 3:
            g = imcpy.GpsFix()
            lon, lat = self.position()
            g.lat, g.lon = math.radians(lat), math.radians(lon)
            g.validity = 511 if (self.gps_valid and self.depth < 0.5) else 0x0003  # date and time only
            g.type = imcpy.GpsFix.TypeEnum.STANDALONE
            g.satellites = self.satellites if g.validity & 0x4 else 0
            g.hdop, g.hacc = 0.9, 2.0
            self._send(g, rng=self.rng_extra)
        if self.fuel_pct is not None and k % 10 == 5:
            f = imcpy.FuelLevel()
            f.value, f.confidence = self.fuel_pct, 90.0
            self._send(f)
        if self.announce and k % 10 == 0:
            a = imcpy.Announce()
            a.sys_name, a.sys_type = self.name, imcpy.SystemType.UUV
            a.lat, a.lon = self.ref
            a.services = f"imc+udp://127.0.0.1:{self.port}/"
            self._send(a)

    def _entity_list(self, dst: int = 0xFFFF) -> None:
        m = imcpy.EntityList()
        m.op = imcpy.EntityList.OperationEnum.REPORT
        m.list = ";".join(f"{label}={i}" for i, label in enumerate(self.entities))
        self._send(m, dst)

    def _noise(self, n: int) -> None:
        if self.silent or n <= 0:
            return
        e = imcpy.EulerAngles()
        e.src, e.dst = self.imc_id, 0xFFFF
        e.timestamp = self.vclock()
        raw = bytearray(imcpy.Packet.serialize(e))
        raw[2:4] = NOISE_ID.to_bytes(2, "little")  # an id the link must skip on its header alone
        for _ in range(n):
            for p in self.peers:
                with contextlib.suppress(OSError):
                    self.sock.sendto(bytes(raw), p)

    # -- receiving --------------------------------------------------------------------------------
    def _on(self, data: bytes) -> None:
        try:
            m = imcpy.Packet.deserialize(data)
        except Exception:
            return
        if m is None:
            return
        self.received[m.msg_name] += 1
        if m.msg_name == "EntityList" and int(m.op) == int(imcpy.EntityList.OperationEnum.QUERY):
            self._entity_list(m.src)
        elif m.msg_name == "Abort":
            self.aborts += 1
            words = f"got abort request from system unknown - 0x{int(m.src):04X} @ 0xFF"
            if self.state == "EXECUTING" and self.answer_start is not None:
                self._plan_reply(self.answer_start, False, words)
            self.state, self.outcome = ("BLOCKED", "FAILURE") if self.state == "EXECUTING" else (self.state,
                                                                                                 self.outcome)
            self.op_mode, self.last_error, self.man_id, self.speed = "ERROR", words, "", 0.0
            self.mans, self.mi = [], 0  # and it surfaces (`_step`)

            def serviced() -> None:
                self.op_mode = "SERVICE"
                if self.state == "BLOCKED":
                    self.state = "READY"

            threading.Timer(0.2, serviced).start()
        elif m.msg_name == "OperationalLimits":
            self.limits = m
        elif m.msg_name == "GetOperationalLimits":
            if self.limits_answer:
                said = imcpy.Packet.deserialize(bytes(imcpy.Packet.serialize(self.limits)))
                said.max_depth += self.limits_skew
                self._send(said, m.src)
        elif m.msg_name == "PlanDB" and int(m.type) == int(imcpy.PlanDB.TypeEnum.REQUEST):
            self._plan_db(m)
        elif m.msg_name == "PlanControl" and int(m.type) == int(imcpy.PlanControl.TypeEnum.REQUEST):
            op = m.op.name
            self.requests.append((op, int(m.request_id), m.plan_id))
            self.request_dst.append(int(m.dst))
            if op == "START":
                if not self.answer:
                    return
                if self.refuse:
                    self._plan_reply(m, False, self.refuse)
                    return
                spec = m.arg if m.arg is not None else self.db.get(m.plan_id)
                if spec is None:
                    self._plan_reply(m, False, "plan load failed: undefined plan")
                    return
                self.specs.append((self.vclock(), spec))
                mans = {pm.maneuver_id: pm.data for pm in spec.maneuvers}
                nxt = {t.source_man: t.dest_man for t in spec.transitions}
                order, cur = [], spec.start_man_id
                while cur in mans and cur not in [o[0] for o in order]:
                    order.append((cur, mans[cur]))
                    cur = nxt.get(cur, "")
                self.mans, self.mi, self.plan_id = order, 0, spec.plan_id
                self.state, self.outcome, self.op_mode, self.last_error = "EXECUTING", "NONE", "MANEUVER", ""
                self.starts_run += 1
                self.answer_start = m
                if self.answer_delay_s > 0:
                    threading.Timer(self.answer_delay_s, self._plan_reply, (m, True, "plan loaded")).start()
                else:
                    self._plan_reply(m, True, "plan loaded")
                self._begin()
            elif op == "STOP":
                if self.state != "EXECUTING":  # DUNE's words, and no plan id, as it answered at a replan
                    m.plan_id = ""
                    self._plan_reply(m, False, "no plan is running, request ignored")
                    return
                self.state, self.outcome, self.op_mode = "READY", "FAILURE", "SERVICE"
                self.man_id, self.speed = "", 0.0
                self._plan_reply(m, True, "plan stopped")

    def _plan_db(self, m: Any) -> None:
        op = m.op.name
        self.db_requests.append((op, int(m.request_id), m.plan_id))
        if not self.db_answer:
            return

        def reply(ok: bool, info: str, arg: Any = None) -> None:
            r = imcpy.PlanDB()
            r.type = imcpy.PlanDB.TypeEnum.SUCCESS if ok else imcpy.PlanDB.TypeEnum.FAILURE
            r.op, r.request_id, r.plan_id, r.info = m.op, m.request_id, m.plan_id, info
            if arg is not None:
                r.arg = arg
            self._send(r, m.src)

        def info(spec: Any) -> Any:
            i = imcpy.PlanDBInformation()
            fields = bytes(spec.serialize_fields())
            i.plan_id, i.plan_size, i.md5 = spec.plan_id, len(fields), hashlib.md5(fields).digest()
            return i

        if self.db_refuse:
            reply(False, self.db_refuse)
        elif op == "SET":
            if m.arg is None or m.arg.plan_id != m.plan_id:
                reply(False, "plan id mismatch" if m.arg is not None else "no plan specification given")
                return
            r = imcpy.PlanDB()
            r.type, r.op, r.request_id, r.plan_id, r.info = (imcpy.PlanDB.TypeEnum.IN_PROGRESS, m.op, m.request_id,
                                                             m.plan_id, "in progress")
            self._send(r, m.src)
            new = m.plan_id not in self.db
            self.db[m.plan_id] = m.arg
            reply(True, "OK (new entry)" if new else "OK (updated)", info(m.arg))
        elif m.plan_id not in self.db:
            reply(False, "undefined plan")
        elif op == "GET":
            reply(True, "OK", self.db[m.plan_id])
        elif op == "GET_INFO":
            reply(True, "OK", info(self.db[m.plan_id]))
        elif op == "DEL":
            del self.db[m.plan_id]
            reply(True, "OK")
        else:
            reply(False, "unsupported operation")

    # -- kinematics ---------------------------------------------------------------------------------
    def _begin(self) -> None:
        if self.mi >= len(self.mans):
            self.man_log.append((self.vclock(), "completed"))
            self.state, self.outcome, self.op_mode, self.man_id, self.speed = "READY", "SUCCESS", "SERVICE", "", 0.0
            done = imcpy.PlanControl()
            done.type, done.op, done.plan_id, done.info = (imcpy.PlanControl.TypeEnum.SUCCESS,
                                                           imcpy.PlanControl.OperationEnum.START, self.plan_id,
                                                           "plan completed")
            self._send(done)
            return
        if self.fail_at is not None and self.mi == self.fail_at:
            self.state, self.outcome, self.op_mode, self.last_error = "BLOCKED", "FAILURE", "ERROR", self.fail_words
            self.man_id, self.speed = "", 0.0
            return
        mid, d = self.mans[self.mi]
        self.man_id = mid
        self.man_log.append((self.vclock(), mid))
        self.targets = self._targets(d)
        name = d.msg_name
        self.man_left_s = float(getattr(d, "duration", 0)) if name in ("Loiter", "StationKeeping") else \
            (self.popup_s if name == "PopUp" else 0.0)
        self.cruise = float(getattr(d, "speed", 0.0)) or 1.5

    def _targets(self, d: Any) -> list[tuple[float, float]]:
        def xy(lat: float, lon: float) -> tuple[float, float]:
            return ((lat - self.ref[0]) * R, (lon - self.ref[1]) * R * math.cos(self.ref[0]))

        x0, y0 = xy(d.lat, d.lon)
        if d.msg_name == "FollowPath":
            return [(x0 + p.x, y0 + p.y) for p in d.points]
        if d.msg_name == "PopUp":
            return []
        return [(x0, y0)]

    def _step(self, dt_s: float) -> None:
        if self.state != "EXECUTING":
            if self.depth > 0:  # at the surface when not running a plan
                self.depth = max(0.0, self.depth - dt_s * self.mult * 0.5)
            return
        self.depth = 2.0  # a plan runs at 2 m (no GPS fix there)
        left = dt_s * self.mult
        while left > 1e-9 and self.state == "EXECUTING":
            if self.targets:
                tx, ty = self.targets[0]
                dx, dy = tx - self.x, ty - self.y
                dist = math.hypot(dx, dy)
                if dist < 1e-6:
                    self.targets.pop(0)
                    continue
                self.psi = math.atan2(dy, dx)
                self.speed = self.cruise
                need = dist / self.cruise
                used = min(need, left)
                self.x += dx / dist * self.cruise * used
                self.y += dy / dist * self.cruise * used
                left -= used
                if used >= need - 1e-9:
                    self.targets.pop(0)
                continue
            self.speed = 0.0
            used = min(self.man_left_s, left)
            self.man_left_s -= used
            left -= used
            if self.man_left_s <= 1e-9:
                self.mi += 1
                self._begin()

    def _run(self) -> None:
        k = 0
        last = time.monotonic()
        next_tel = last
        noise_debt = 0.0
        self._entity_list()
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
                if not self.silent and not (self.drop and self.rng.random() < self.drop):
                    self._on(data)
            except (TimeoutError, OSError):
                pass
            now = time.monotonic()
            self._step(now - last)
            noise_debt += (now - last) * self.noise_per_s
            last = now
            if now >= next_tel:
                self._telemetry(k)
                k += 1
                next_tel += 0.1
                n = int(noise_debt)
                noise_debt -= n
                self._noise(n)


def small_mission(n: int = 2) -> Mission:
    """n vehicles off Leixões with a CTD cast each: the missions the stand-in tests fly."""
    vehicles, tasks = [], []
    for i in range(n):
        lon, lat = -8.704 + 0.0006 * i, 41.186 + 0.0003 * i
        vehicles.append({"id": f"auv-{i + 1}", "depot": [lon, lat], "speed_mps": 1.0, "battery_wh": 700,
                         "move_w": 14, "payloads": ["ctd", "sidescan"]})
        tasks.append({"id": f"ctd-{i + 1}", "type": "sample", "payload": "ctd", "point": [lon + 0.0012, lat - 0.0004]})
    return Mission.model_validate({"name": "imc-small", "vehicles": vehicles, "tasks": tasks,
                                   "settings": {"communicate_s": 30, "sample_s": 40}})
