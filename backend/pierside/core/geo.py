"""Geography: WGS84 in and out, a local metric frame inside, geodesic distances.

Planning needs metres (coverage lines, swaths, distances); the operator and the contract speak
lon/lat. One azimuthal-equidistant frame per mission, centred on the fleet's depots (as the
contract's checker does), keeps distortion far below a swath over the few kilometres a mission
spans.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from functools import lru_cache

import numpy as np
import shapely
from pyproj import Geod, Transformer
from shapely.geometry.base import BaseGeometry

GEOD = Geod(ellps="WGS84")

LonLat = tuple[float, float]
XY = tuple[float, float]


def distance_m(a: Sequence[float], b: Sequence[float]) -> float:
    """Geodesic distance between two [lon, lat] points, metres."""
    return float(GEOD.inv(a[0], a[1], b[0], b[1])[2])


def path_length_m(path: Sequence[Sequence[float]]) -> float:
    if len(path) < 2:
        return 0.0
    lons = [p[0] for p in path]
    lats = [p[1] for p in path]
    return float(GEOD.line_length(lons, lats))


@lru_cache(maxsize=256)
def _transformers(lon0: float, lat0: float) -> tuple[Transformer, Transformer]:
    crs = f"+proj=aeqd +lat_0={lat0} +lon_0={lon0} +datum=WGS84 +units=m"
    fwd = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    inv = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    return fwd, inv


class LocalFrame:
    """Azimuthal equidistant projection around (lon0, lat0), metres east/north."""

    def __init__(self, lon0: float, lat0: float) -> None:
        self.lon0 = round(lon0, 9)
        self.lat0 = round(lat0, 9)
        self._fwd, self._inv = _transformers(self.lon0, self.lat0)

    @classmethod
    def around(cls, points: Iterable[Sequence[float]]) -> LocalFrame:
        pts = list(points)
        if not pts:
            raise ValueError("a frame needs at least one point")
        return cls(sum(p[0] for p in pts) / len(pts), sum(p[1] for p in pts) / len(pts))

    def to_xy(self, p: Sequence[float]) -> XY:
        x, y = self._fwd.transform(p[0], p[1])
        return (float(x), float(y))

    def to_xy_array(self, points: Sequence[Sequence[float]]) -> np.ndarray:
        """(N, 2) metres east/north of N [lon, lat] points, in one call."""
        if not points:
            return np.zeros((0, 2))
        pts = np.asarray(points, dtype=float)
        x, y = self._fwd.transform(pts[:, 0], pts[:, 1])
        return np.column_stack((x, y))

    def to_lonlat(self, p: Sequence[float]) -> LonLat:
        lon, lat = self._inv.transform(p[0], p[1])
        return (float(lon), float(lat))

    def geom_to_xy(self, g: BaseGeometry) -> BaseGeometry:
        return shapely.transform(g, lambda c: np.column_stack(self._fwd.transform(c[:, 0], c[:, 1])))

    def geom_to_lonlat(self, g: BaseGeometry) -> BaseGeometry:
        return shapely.transform(g, lambda c: np.column_stack(self._inv.transform(c[:, 0], c[:, 1])))

    def path_to_lonlat(self, path: Iterable[Sequence[float]]) -> list[LonLat]:
        return [self.to_lonlat(p) for p in path]
