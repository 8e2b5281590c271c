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
    status: str  # running | done | aborted | interrupted | failed
    state: dict[str, Any]  # the executive's snapshot (sim time, vehicles, progress, the fleet's state)
    created_at: str
    updated_at: str
    summary: dict[str, Any] | None = None  # what a listing shows (kept in its own column)
    ratios: dict[str, list[float]] | None = None  # finished: actual/planned per action type


@dataclass
class ExecutionSummaryRow:
    id: str
    plan_id: str
    status: str
    summary: dict[str, Any]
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
    def save_execution(self, rec: ExecutionRecord, events: list[dict[str, Any]] | None = None) -> None:
        """The snapshot and the events up to it, in one transaction."""
        ...
    def get_execution(self, execution_id: str) -> ExecutionRecord | None: ...
    def list_executions(self, status: str | None = None) -> list[ExecutionRecord]: ...
    def list_execution_summaries(self, status: str | None = None, limit: int = 10000,
                                 offset: int = 0) -> list[ExecutionSummaryRow]: ...
    def execution_ratios(self) -> list[dict[str, Any]]:
        """Finished executions' {"ratios": ...}; ones stored before ratios were kept give {"records": ...}."""
        ...
    def append_events(self, execution_id: str, events: list[dict[str, Any]]) -> None:
        """Events carrying `seq` are stored at that seq (a retried write stores nothing twice);
        others after the last one."""
        ...
    def list_events(self, execution_id: str, after: int = 0, limit: int = 10000) -> list[dict[str, Any]]: ...
    def truncate_events(self, execution_id: str, after: int) -> int:
        """Drop the events after `after` (a restart resumes from the snapshot holding that seq)."""
        ...

    def close(self) -> None: ...
