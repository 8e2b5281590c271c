"""Shortest paths at sea around what is forbidden: a visibility graph over the obstacles' corners.

Shortest paths among polygonal obstacles bend only at the obstacles' convex corners, so the graph
has as nodes the convex corners of the forbidden region grown by the safety margin (mitred, then
simplified by a fifth of the margin: a few hundred corners for a harbour), and as edges the
straight legs that stay clear. Between two places the way is the straight leg when it is clear,
else the best of place -> corner -> (corners) -> corner -> place, a min-plus product over the
corners' all-pairs shortest paths (scipy's Dijkstra). Chosen over a grid with A* on measurement
(docs/benchmarks.md): the paths are exact for the polygons, a few hundred nodes whatever the
mission's extent, and every test is one vectorised shapely call.

"Clear" has two strengths: a leg between two places in open water keeps the margin (it may not
come within 3/4 of it: the corners lie on the margin's edge, simplified inward by at most a fifth);
a leg from a place inside the margin (a survey's entry by a pier, a sample point by a shoal) need
only stay out of the hard region (keep-out areas shrunk by half the contract's metre, the shallow
water itself): the way out of the margin is the one straight leg.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import shapely
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path
from shapely.geometry.base import BaseGeometry
from shapely.geometry.polygon import orient

HARD_EDGE_M = 0.05
MIN_CORNER_M = 1.0  # corners stand at least this far from what is forbidden
SIMPLIFY_FRAC = 0.2
SOFT_FRAC = 0.75
LEG_CHUNK = 200_000  # legs are made and tested this many at a time (~25 MB of geometries)
CHUNK_ENTRIES = 4_000_000  # the min-plus product works in chunks of this many entries (32 MB)


class RoutesTimeout(TimeoutError):
    """The ways were not found by the deadline."""


def _blocked(p: np.ndarray, q: np.ndarray, region: BaseGeometry) -> np.ndarray:
    """(N,) bool: the segment p[i] -> q[i] meets `region` (prepared). One vectorised GEOS call per
    chunk: a prepared polygon indexes its own edges, 3 times faster here than an R-tree of the legs
    (whose long legs' boxes overlap nearly every piece of the region)."""
    out = np.zeros(len(p), dtype=bool)
    if not len(p) or region.is_empty:
        return out
    shapely.prepare(region)
    for c in range(0, len(p), LEG_CHUNK):
        lines = shapely.linestrings(np.stack([p[c:c + LEG_CHUNK], q[c:c + LEG_CHUNK]], axis=1))
        out[c:c + LEG_CHUNK] = shapely.intersects(region, lines)
    return out


def _convex_corners(g: BaseGeometry) -> np.ndarray:
    """Vertices where the boundary of `g` turns towards its inside (its convex corners)."""
    out = []
    for poly in getattr(g, "geoms", [g]):
        if poly.is_empty or poly.geom_type != "Polygon":
            continue
        poly = orient(poly, 1.0)  # the inside on the left of every ring
        for ring in (poly.exterior, *poly.interiors):
            c = np.asarray(ring.coords)[:-1]
            if len(c) < 3:
                continue
            a, b = c - np.roll(c, 1, axis=0), np.roll(c, -1, axis=0) - c
            cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
            out.append(c[cross > 1e-9])
    return np.concatenate(out) if out else np.zeros((0, 2))


@dataclass
class SeaGraph:
    """Ways around `forbidden` keeping `margin_m` where the water allows (local metres)."""

    forbidden: BaseGeometry
    hard: BaseGeometry
    margin_m: float
    corners: np.ndarray = field(init=False, repr=False)
    hard_test: BaseGeometry = field(init=False, repr=False)
    _soft: BaseGeometry = field(init=False, repr=False)
    _cd: np.ndarray = field(init=False, repr=False)  # (K, K) corner-to-corner shortest metres
    _cpred: np.ndarray = field(init=False, repr=False)  # (K, K) predecessors
    _built: bool = field(default=False, init=False, repr=False)

    def __post_init__(self) -> None:
        # a leg may touch the hard region's edge (a survey cut back to it starts there): tested
        # against the region shrunk by a few centimetres
        self.hard_test = self.hard.buffer(-HARD_EDGE_M) if not self.hard.is_empty else self.hard

    def _build(self) -> None:
        """The corners and their shortest paths, made when first needed (a survey's graph is only
        asked for a way when its lines cross a shoal)."""
        if self._built:
            return
        self._built = True
        reach = max(self.margin_m, MIN_CORNER_M)
        if self.forbidden.is_empty:
            self.corners = np.zeros((0, 2))
            self._soft = self.forbidden
            self._cd = np.zeros((0, 0))
            self._cpred = np.zeros((0, 0), dtype=np.int32)
            return
        grown = self.forbidden.buffer(reach, join_style="mitre", mitre_limit=2.0)
        grown = grown.simplify(SIMPLIFY_FRAC * reach, preserve_topology=True)
        self._soft = self.forbidden.buffer(SOFT_FRAC * reach * (1 - SIMPLIFY_FRAC), quad_segs=2)
        corners = _convex_corners(grown)
        # a corner in the hard region (two obstacles closer than the margin) is no way through
        if len(corners):
            inside = shapely.contains_xy(self.hard, corners[:, 0], corners[:, 1]) if not self.hard.is_empty else None
            if inside is not None:
                corners = corners[~inside]
        self.corners = corners
        K = len(corners)
        if K == 0:
            self._cd = np.zeros((0, 0))
            self._cpred = np.zeros((0, 0), dtype=np.int32)
            return
        i, j = np.triu_indices(K, 1)
        ok = ~_blocked(corners[i], corners[j], self._soft)
        w = np.hypot(*(corners[i[ok]] - corners[j[ok]]).T)
        graph = csr_matrix((np.concatenate([w, w]), (np.concatenate([i[ok], j[ok]]), np.concatenate([j[ok], i[ok]]))),
                           shape=(K, K))
        self._cd, self._cpred = shortest_path(graph, method="D", directed=False, return_predecessors=True)

    # -- legs -----------------------------------------------------------------------------------
    def in_margin(self, xy: np.ndarray) -> np.ndarray:
        self._build()
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        if self.forbidden.is_empty or not len(xy):
            return np.zeros(len(xy), dtype=bool)
        return shapely.contains_xy(self._soft, xy[:, 0], xy[:, 1])

    def clear(self, p: np.ndarray, q: np.ndarray, p_in: np.ndarray, q_in: np.ndarray) -> np.ndarray:
        """(N,) bool: the legs p[i] -> q[i] may be flown straight."""
        self._build()
        p, q = np.asarray(p, float).reshape(-1, 2), np.asarray(q, float).reshape(-1, 2)
        out = np.ones(len(p), dtype=bool)
        if self.forbidden.is_empty or not len(p):
            return out
        near = p_in | q_in
        if (~near).any():
            out[~near] = ~_blocked(p[~near], q[~near], self._soft)
        if near.any():
            out[near] = ~_blocked(p[near], q[near], self.hard_test)
        return out

    def _to_corners(self, xy: np.ndarray, inside: np.ndarray) -> np.ndarray:
        """(P, K) metres from each point straight to each corner it sees (inf where it does not)."""
        P, K = len(xy), len(self.corners)
        out = np.full((P, K), np.inf)
        if not P or not K:
            return out
        pi, ci = np.repeat(np.arange(P), K), np.tile(np.arange(K), P)
        ok = self.clear(xy[pi], self.corners[ci], inside[pi], np.zeros(len(ci), dtype=bool))
        out[pi[ok], ci[ok]] = np.hypot(*(xy[pi[ok]] - self.corners[ci[ok]]).T)
        return out

    # -- all pairs --------------------------------------------------------------------------------
    def all_pairs(self, xy: np.ndarray, stop_at: float | None = None) -> Routes:
        """Shortest metres between every two of the points (P, 2), and how to rebuild each way.
        `stop_at` (time.perf_counter()): given up then, with `RoutesTimeout`."""

        def in_time() -> None:
            if stop_at is not None and time.perf_counter() > stop_at:
                raise RoutesTimeout(f"the ways between {len(xy)} places were not found in time")

        self._build()
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        P = len(xy)
        dist = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
        via = np.full((P, P), -1, dtype=np.int32)  # the last corner before j on the way i -> j
        if self.forbidden.is_empty or P < 2:
            return Routes(self, xy, dist, via, np.zeros((P, 0), dtype=np.int32))
        inside = self.in_margin(xy)
        i, j = np.triu_indices(P, 1)
        in_time()
        blocked = ~self.clear(xy[i], xy[j], inside[i], inside[j])
        in_time()
        bi, bj = i[blocked], j[blocked]
        first = np.zeros((P, len(self.corners)), dtype=np.int32)
        if bi.size:
            pc = self._to_corners(xy, inside)  # (P, K)
            in_time()
            K = len(self.corners)
            if K:
                # G[i, b] = min_a pc[i, a] + cd[a, b]: from place i to corner b through the corners
                G = np.empty((P, K))
                rows = max(1, CHUNK_ENTRIES // (K * K))
                for r in range(0, P, rows):
                    s = pc[r:r + rows, :, None] + self._cd[None, :, :]
                    first[r:r + rows] = np.argmin(s, axis=1)
                    G[r:r + rows] = np.take_along_axis(s, first[r:r + rows, None, :], axis=1)[:, 0, :]
                for r in range(0, bi.size, 4096):
                    a, b = bi[r:r + 4096], bj[r:r + 4096]
                    s = G[a] + pc[b]  # (n, K): i -> corner -> j
                    k = np.argmin(s, axis=1)
                    d = s[np.arange(len(a)), k]
                    via[a, b] = k
                    dist[a, b] = d
                    # j -> i is the same way reversed: remembered from i's side (see Routes.way)
                    via[b, a] = -2
                    dist[b, a] = d
            else:
                dist[bi, bj] = dist[bj, bi] = np.inf
        return Routes(self, xy, dist, via, first)

    def way(self, p: tuple[float, float], q: tuple[float, float]) -> list[tuple[float, float]] | None:
        """The shortest way between two points (their polyline), None when there is none."""
        r = self.all_pairs(np.array([p, q]))
        return r.way(0, 1)


@dataclass
class Routes:
    """All-pairs shortest ways between a set of points, rebuilt on demand."""

    graph: SeaGraph
    xy: np.ndarray
    dist: np.ndarray  # (P, P) metres, inf where there is no way
    via: np.ndarray  # (P, P) -1: straight; -2: the reverse of (j, i); k >= 0: the last corner
    first: np.ndarray  # (P, K) the first corner on the way from i to corner k

    def way(self, i: int, j: int) -> list[tuple[float, float]] | None:
        if i == j:
            return [tuple(self.xy[i])]  # type: ignore[list-item]
        if not math.isfinite(self.dist[i, j]):
            return None
        k = int(self.via[i, j])
        if k == -2:
            w = self.way(j, i)
            return None if w is None else w[::-1]
        if k == -1:
            return [tuple(self.xy[i]), tuple(self.xy[j])]  # type: ignore[list-item]
        a = int(self.first[i, k])
        chain = [k]
        pred = self.graph._cpred
        while chain[-1] != a:
            chain.append(int(pred[a, chain[-1]]))
        corners = [tuple(self.graph.corners[c]) for c in reversed(chain)]
        return [tuple(self.xy[i]), *corners, tuple(self.xy[j])]  # type: ignore[list-item]
