"""The store: missions, plans (with their PDDL texts), executions and their events.

Documents are kept as JSON next to the few columns queries need. Every method is one
transaction: a write happens whole or not at all.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol


@dataclass
class MissionRecord:
    id: str
    doc: dict[str, Any]  # the mission document as submitted (validated)
    created_at: str
    updated_at: str


@dataclass
class ExecutionRecord:
    id: str
    plan_id: str
    status: str  # running | done | aborted | interrupted
    state: dict[str, Any]  # the executive's snapshot (sim time, vehicles, progress)
    created_at: str
    updated_at: str


class NotFound(KeyError):
    pass


class Store(Protocol):
    schema_version: int

    # missions
    def create_mission(self, mission_id: str, doc: dict[str, Any]) -> MissionRecord: ...
    def get_mission(self, mission_id: str) -> MissionRecord | None: ...
    def list_missions(self, limit: int = 200, offset: int = 0) -> list[MissionRecord]: ...
    def update_mission(self, mission_id: str, doc: dict[str, Any]) -> MissionRecord: ...
    def delete_mission(self, mission_id: str) -> bool: ...

    # plans
    def save_plan(self, plan: dict[str, Any], pddl: dict[str, str] | None = None) -> None: ...
    def get_plan(self, plan_id: str) -> dict[str, Any] | None: ...
    def get_pddl(self, plan_id: str) -> dict[str, str] | None: ...
    def list_plans(self, mission_id: str) -> list[dict[str, Any]]: ...
    def mark_stale_solves(self) -> int: ...

    # executions
    def save_execution(self, rec: ExecutionRecord) -> None: ...
    def get_execution(self, execution_id: str) -> ExecutionRecord | None: ...
    def list_executions(self, status: str | None = None) -> list[ExecutionRecord]: ...
    def append_events(self, execution_id: str, events: list[dict[str, Any]]) -> None: ...
    def list_events(self, execution_id: str, after: int = 0, limit: int = 10000) -> list[dict[str, Any]]: ...

    def close(self) -> None: ...
