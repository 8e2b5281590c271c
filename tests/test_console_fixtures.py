"""The console's vitest fixtures (frontend/tests/fixtures/server-messages.json) are the server's
messages: captured from a real server by scripts/capture_console_fixtures.py. Each must still be a
valid message of the server's models as they are now, so a renamed or removed field on the server
fails here until the fixtures are captured again (and the console's handlers run over them)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pierside.models.execution import EXECUTION_MESSAGES, PLANNING_MESSAGES, wire

FIXTURES = Path(__file__).resolve().parents[1] / "frontend" / "tests" / "fixtures" / "server-messages.json"
CAPTURED = json.loads(FIXTURES.read_text())


@pytest.mark.parametrize("stream", ["execution", "replay", "supplement"])
def test_every_execution_fixture_is_the_servers_message_as_it_serialises_it(stream: str) -> None:
    assert CAPTURED[stream]
    for msg in CAPTURED[stream]:
        # extra="forbid" refuses a field the server no longer has; the round trip, a field it lacks
        assert wire(EXECUTION_MESSAGES.validate_python(msg)) == msg


def test_every_planning_fixture_is_the_servers_message() -> None:
    assert {m["type"] for m in CAPTURED["planning"]} == {"started", "progress", "done"}
    for msg in CAPTURED["planning"]:
        assert wire(PLANNING_MESSAGES.validate_python(msg)) == msg


def test_the_live_stream_was_captured_whole_and_a_replay_ends_as_it_did() -> None:
    live = CAPTURED["execution"]
    seqs = [m["seq"] for m in live if m["type"] != "state"]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert live[-1]["type"] == "done" and CAPTURED["replay"][-1] == live[-1]
