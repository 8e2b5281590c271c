"""What the OpenAPI document says beyond the models: bounded path ids, and links between operations.

Ids are the server's own (`m-…`, `p-…`, `x-…`) or a script's: letters, digits, '_', '.', '-', at
most 64, so an id that cannot exist is refused by validation (422) before any store sees it (a NUL
in a PostgreSQL query is an error, not a miss). Links tell a client, and stateful fuzzing, which
operation takes the id another one returns: a mission leads to its plans, a plan to its
executions, IMC and evaluation.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import Path

ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$"
ID_MAX = 64


def id_path(what: str) -> Any:
    return Path(min_length=1, max_length=ID_MAX, pattern=ID_PATTERN, description=f"The {what}'s id")


MissionId = Annotated[str, id_path("mission")]
PlanId = Annotated[str, id_path("plan")]


def _ref(method: str, path: str) -> str:
    # a JSON pointer into `paths` (RFC 6901: '~' -> '~0', '/' -> '~1'); independent of operation ids
    return "#/paths/" + path.replace("~", "~0").replace("/", "~1") + "/" + method.lower()


def link(method: str, path: str, description: str, **parameters: str) -> dict[str, Any]:
    return {"operationRef": _ref(method, path), "parameters": parameters, "description": description}


MISSION_ID = "$response.body#/id"
PLAN_ID = "$response.body#/id"

MISSION_LINKS = {
    "GetMission": link("GET", "/api/missions/{mission_id}", "Read the stored mission", mission_id=MISSION_ID),
    "ReplaceMission": link("PUT", "/api/missions/{mission_id}", "Replace it", mission_id=MISSION_ID),
    "DeleteMission": link("DELETE", "/api/missions/{mission_id}", "Delete it", mission_id=MISSION_ID),
    "PlanMission": link("POST", "/api/missions/{mission_id}/plans", "Plan it", mission_id=MISSION_ID),
    "ListPlans": link("GET", "/api/missions/{mission_id}/plans", "Its plans", mission_id=MISSION_ID),
}

PLAN_LINKS = {
    "GetPlan": link("GET", "/api/plans/{plan_id}", "Read the plan", plan_id=PLAN_ID),
    "GetPddl": link("GET", "/api/plans/{plan_id}/pddl", "Its PDDL texts", plan_id=PLAN_ID),
    "StartExecution": link("POST", "/api/plans/{plan_id}/executions", "Execute it with the simulated fleet",
                           plan_id=PLAN_ID),
    "EvaluatePlan": link("GET", "/api/plans/{plan_id}/evaluate", "Its Monte-Carlo evaluation", plan_id=PLAN_ID),
    "VehicleImc": link("GET", "/api/plans/{plan_id}/vehicles/{vehicle}/imc", "The first step's vehicle's IMC plan",
                       plan_id=PLAN_ID, vehicle="$response.body#/steps/0/vehicle"),
    "ListMissionPlans": link("GET", "/api/missions/{mission_id}/plans", "The mission's plans",
                             mission_id="$response.body#/mission_id"),
}
