"""Split long surveys into parts that different vehicles can take.

The contract judges a survey step by the coverage of its task's whole polygon, so a survey can
only be shared between vehicles by making it several tasks. This turns one mission into another
whose long survey tasks are replaced by equal-duration parts (`area-1.1`, `area-1.2`, …); the
operator (or a script) looks at it and stores it like any other mission.
"""

from __future__ import annotations

import math

from ..models.mission import Mission, SurveyTask
from .coverage import plan_coverage, split_area
from .geo import LocalFrame

MAX_PARTS = 12


def survey_seconds(mission: Mission, task: SurveyTask, frame: LocalFrame) -> float | None:
    """How long the fastest capable vehicle takes to fly the task's coverage path."""
    speeds = [v.speed_mps for v in mission.vehicles if v.available and task.payload in v.payloads]
    if not speeds:
        return None
    cov = plan_coverage(frame.geom_to_xy(task.area.to_shapely()), mission.catalogue()[task.payload].swath_m)
    return cov.length_m / max(speeds)


def split_long_surveys(mission: Mission, max_survey_s: float) -> tuple[Mission, dict[str, list[str]]]:
    """(new mission, {original task id: [part ids]}) for the surveys longer than max_survey_s."""
    if not max_survey_s > 0:
        raise ValueError("max_survey_s must be positive")
    frame = LocalFrame.around(v.depot for v in mission.vehicles)
    tasks, parts_of = [], {}
    taken = {t.id.lower() for t in mission.tasks} | {v.id.lower() for v in mission.vehicles}
    for t in mission.tasks:
        secs = survey_seconds(mission, t, frame) if isinstance(t, SurveyTask) else None
        if secs is None or secs <= max_survey_s:
            tasks.append(t)
            continue
        n = min(MAX_PARTS, math.ceil(secs / max_survey_s))
        pieces = split_area(frame.geom_to_xy(t.area.to_shapely()), n)
        ids = []
        for k, piece in enumerate(pieces, start=1):
            pid = f"{t.id}.{k}"
            while pid.lower() in taken:
                pid += "x"
            taken.add(pid.lower())
            ring = [list(frame.to_lonlat(p)) for p in piece.exterior.coords]
            holes = [[list(frame.to_lonlat(p)) for p in h.coords] for h in piece.interiors]
            ring[-1] = ring[0]
            tasks.append(SurveyTask.model_validate({
                "id": pid, "type": "survey", "payload": t.payload,
                "area": {"type": "Polygon", "coordinates": [ring, *holes]},
            }))
            ids.append(pid)
        parts_of[t.id] = ids
    return Mission.model_validate({**mission.model_dump(mode="json", exclude_none=True),
                                   "tasks": [x.model_dump(mode="json", exclude_none=True) for x in tasks]}), parts_of
