"""The built-in payload catalogue (NEPTUS planner plugin figures, contract v1)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class PayloadSpec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    power_w: float = Field(ge=0, le=10_000, description="Power drawn while the payload is on, W")
    swath_m: float = Field(gt=0, le=1000, description="Width of sea floor the payload covers, m")
    altitude_m: float | None = Field(
        None, ge=0, le=500, description="Altitude above the bottom for surveys; default per payload kind"
    )


BUILTIN_PAYLOADS: dict[str, PayloadSpec] = {
    "sidescan": PayloadSpec(power_w=4, swath_m=30, altitude_m=5),
    "multibeam": PayloadSpec(power_w=5, swath_m=15, altitude_m=5),
    "edgetech": PayloadSpec(power_w=27, swath_m=50, altitude_m=8),
    "camera": PayloadSpec(power_w=50, swath_m=5, altitude_m=2),
    "ctd": PayloadSpec(power_w=0, swath_m=100, altitude_m=None),
}
