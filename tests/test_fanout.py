"""The bus across processes (api/fanout.py) on a throw-away PostgreSQL: what one publishes reaches
the others in order, large messages (past NOTIFY's 8000 bytes) whole, never its own sender."""

from __future__ import annotations

import asyncio

import pg_cluster

from pierside.api.bus import EventBus
from pierside.api.fanout import MAX_PAYLOAD, Assembler, PgFanout, payloads


def test_large_messages_go_in_pieces_and_come_back_whole():
    big = {"type": "done", "discrepancy": [{"step": i, "note": "é" * 50} for i in range(400)]}
    parts = payloads("a", 7, "execution:x", big)
    assert len(parts) > 1 and all(len(p.encode()) < 8000 for p in parts)
    small = payloads("a", 8, "execution:x", {"type": "state"})
    assert len(small) == 1 and len(small[0].encode()) <= MAX_PAYLOAD
    asm = Assembler()
    assert [asm.feed(p) for p in parts[:-1]] == [None] * (len(parts) - 1)
    assert asm.feed(parts[-1]) == ("a", "execution:x", big)
    assert asm.feed(small[0]) == ("a", "execution:x", {"type": "state"})


def test_two_processes_buses_share_what_they_publish():
    url = pg_cluster.fresh_database()

    async def run() -> tuple[list, list, list]:
        buses = [EventBus(), EventBus()]
        fans = [PgFanout(url, f"p{i}", on_message=b.deliver) for i, b in enumerate(buses)]
        for b, f in zip(buses, fans, strict=True):
            b.bind(asyncio.get_running_loop())
            b.relay = f.publish
            await f.start()
        big = {"type": "done", "seq": 3, "discrepancy": [{"step": i, "x": "y" * 40} for i in range(500)]}
        async with buses[1].subscribe("execution:e") as far, buses[0].subscribe("execution:e") as near:
            for k in (1, 2):
                buses[0].publish("execution:e", {"type": "event", "seq": k})
            buses[0].publish("execution:e", big)
            buses[0].publish("progress:m", {"type": "started"})  # nobody follows it there
            got = [await asyncio.wait_for(far.get(), 10) for _ in range(3)]
            await asyncio.sleep(0.3)
            mine = [near.get_nowait() for _ in range(near.qsize())]
            extra = [far.get_nowait() for _ in range(far.qsize())]
        for f in fans:
            await f.close()
        return got, mine, extra

    try:
        got, mine, extra = asyncio.run(run())
    finally:
        pg_cluster.drop_database(url)
    assert [m["seq"] for m in got] == [1, 2, 3] and len(got[2]["discrepancy"]) == 500
    assert [m["seq"] for m in mine] == [1, 2, 3]  # delivered here once: its own NOTIFYs are skipped
    assert extra == []
