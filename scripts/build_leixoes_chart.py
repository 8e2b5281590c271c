"""Regenerate the chart of the Leixões examples (domains/examples/leixoes-phase{1,2}.json).

    .venv/bin/python scripts/build_leixoes_chart.py [--dune DIR] [--check]

- `keep_out`: the breakwaters, piers, the cruise terminal and the land of the console's basemap
  (frontend/src/data/leixoes.geojson, features of kind breakwater, pier, building and land),
  clipped to a box 2 km around both missions, read with pierside.core.keepout_import;
- `depth`: the APDL soundings of LSTS DUNE's etc/simulation/bathymetry-apdl.ini (13,137 of them,
  read with pierside.core.depth_import.dune_bathymetry), with their source and licence;
- `vehicles[].min_depth_m`: MIN_DEPTH_M below.

Everything else in the examples is left as it is. The script checks that every depot, vehicle
position and sample point is outside every keep-out area (shrunk by 1 m) and in water at least
its vehicles' min_depth_m deep, and that every survey keeps something to work in, then prints
the depth at each of them. Running it again changes nothing; `--check` only says whether the
examples are what it would write (exit status 1 if not).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

import numpy as np
import shapely

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "backend"))

from pierside.cli import mission_json  # noqa: E402
from pierside.core.chart import Chart  # noqa: E402
from pierside.core.depth_import import dune_bathymetry  # noqa: E402
from pierside.core.geo import LocalFrame  # noqa: E402
from pierside.core.keepout_import import geojson_keep_out  # noqa: E402
from pierside.models.mission import Mission  # noqa: E402

EXAMPLES = [ROOT / "domains" / "examples" / f"leixoes-phase{k}.json" for k in (1, 2)]
BASEMAP = ROOT / "frontend" / "src" / "data" / "leixoes.geojson"
DUNE_INI = Path("etc") / "simulation" / "bathymetry-apdl.ini"
KINDS = ("breakwater", "pier", "building", "land")
CLIP_M = 2000.0  # the box around the missions the keep-out areas are clipped to
# the basemap's names -> the example's id and reason (a name not here gets a slug and "kind (name)")
NAMES = {
    "North breakwater (Quebra-mar Norte)": ("north-breakwater", "breakwater (Quebra-mar Norte)"),
    "South breakwater (Quebra-mar Sul)": ("south-breakwater", "breakwater (Quebra-mar Sul)"),
    "Pier (oil terminal berth A)": ("oil-terminal-berth-a", "pier (oil terminal, berth A)"),
    "Oil terminal berth B": ("oil-terminal-berth-b", "pier (oil terminal, berth B)"),
    "Leixões cruise terminal": ("cruise-terminal", "building (Leixões cruise terminal)"),
    "Leça da Palmeira": ("land-leca-da-palmeira", "land (Leça da Palmeira)"),
    "Matosinhos": ("land-matosinhos", "land (Matosinhos)"),
}
# the least water each LAUV moves or surveys in: the depots are in 3.9-4.4 m of water (noptilus-3's
# is north of the soundings, depth unknown). At least 3 m: near the bottom DUNE's bottom tracking
# (Control.Path.VectorField) holds 2.5 m of altitude whatever the maneuver's z and warns "water
# column not deep enough" in less water (docs/dune.md); noptilus-2 carries the EdgeTech and works deepest
MIN_DEPTH_M = {"noptilus-1": 3.0, "noptilus-2": 3.5, "noptilus-3": 3.0}
SOURCE = (
    "LSTS DUNE, etc/simulation/bathymetry-apdl.ini: APDL (Administração dos Portos do Douro, Leixões e "
    "Viana do Castelo) soundings of the port of Leixões, metres of water, distributed with DUNE "
    "(© Universidade do Porto - LSTS) under the EUPL v1.1"
)


def dune_dir(arg: str | None) -> Path:
    if arg:
        return Path(arg)
    return Path(os.environ.get("PIERSIDE_DUNE_DIR", ROOT.parent / "shared" / "dune"))


def places(doc: dict) -> list[tuple[float, float]]:
    pts: list[tuple[float, float]] = []
    for v in doc["vehicles"]:
        pts.append(tuple(v["depot"]))
        if v.get("position"):
            pts.append(tuple(v["position"]))
    for t in doc["tasks"]:
        if t["type"] == "sample":
            pts.append(tuple(t["point"]))
        else:
            pts.extend(tuple(p) for ring in t["area"]["coordinates"] for p in ring)
    return pts


def clip_box(docs: list[dict]) -> tuple[float, float, float, float]:
    pts = np.array([p for d in docs for p in places(d)])
    (w, s), (e, n) = pts.min(axis=0), pts.max(axis=0)
    dlat = CLIP_M / 111_320.0
    dlon = dlat / math.cos(math.radians((s + n) / 2))
    return (math.floor((w - dlon) * 1000) / 1000, math.floor((s - dlat) * 1000) / 1000,
            math.ceil((e + dlon) * 1000) / 1000, math.ceil((n + dlat) * 1000) / 1000)


def keep_out(box: tuple[float, float, float, float]) -> list[dict]:
    basemap = json.loads(BASEMAP.read_text(encoding="utf-8"))
    feats = []
    for f in basemap["features"]:
        kind, name = f["properties"].get("kind"), f["properties"].get("name", "")
        if kind not in KINDS:
            continue
        fid, reason = NAMES.get(name, (None, f"{kind} ({name})"))
        props = {"name": name, "reason": reason}
        feats.append({"type": "Feature", "properties": props, "geometry": f["geometry"],
                      **({"id": fid} if fid else {})})
    got = geojson_keep_out({"type": "FeatureCollection", "features": feats}, clip=box)
    return got.keep_out


def build(doc: dict, areas: list[dict], soundings: list) -> dict:
    out = dict(doc)
    out["vehicles"] = [{**v, "min_depth_m": MIN_DEPTH_M.get(v["id"], v.get("min_depth_m", 0.0))}
                       for v in doc["vehicles"]]
    out["keep_out"] = areas
    out["depth"] = {"soundings": [list(s) for s in soundings], "source": SOURCE}
    return out


def _stats(d: np.ndarray) -> str:
    d = d[np.isfinite(d)]
    if not len(d):
        return "depth unknown"
    return f"min {d.min():5.2f}  median {np.median(d):5.2f}  max {d.max():5.2f} m"


def check(doc: dict) -> list[str]:
    """What is wrong with the example's chart (nothing, for a sensible harbour mission); prints
    the depths it measured."""
    mission = Mission.model_validate(doc)
    frame = LocalFrame.around(v.depot for v in mission.vehicles)
    chart = Chart.of(mission, frame)
    wrong = []
    print(f"{mission.name}: {len(chart.zones)} keep-out areas, {len(chart.sounding_xy)} soundings")

    def at(lonlat) -> float:
        return float(chart.depth_at(np.array([frame.to_xy(lonlat)]))[0])

    for v in mission.vehicles:
        for what, p in (("depot", v.depot), ("position", v.position)):
            if p is None:
                continue
            xy = frame.to_xy(p)
            if (z := chart.zone_at(xy)) is not None:
                wrong.append(f"{v.id}'s {what} is inside keep-out area {z.id}")
            d = at(p)
            if math.isfinite(d) and d < v.min_depth_m:
                wrong.append(f"{v.id}'s {what} is in {d:.2f} m of water, less than its {v.min_depth_m} m")
            print(f"  {what:<8} {v.id:<14} {d:6.2f} m  (min_depth_m {v.min_depth_m})"
                  if math.isfinite(d) else f"  {what:<8} {v.id:<14}  depth unknown (north of the soundings)")
    for t in mission.tasks:
        able = [v for v in mission.vehicles if t.payload in v.payloads]
        if t.type == "sample":
            xy = frame.to_xy(t.point)
            if (z := chart.zone_at(xy)) is not None:
                wrong.append(f"task {t.id}'s point is inside keep-out area {z.id}")
            d = at(t.point)
            if math.isfinite(d) and all(d < v.min_depth_m for v in able):
                wrong.append(f"task {t.id}'s point is in {d:.2f} m of water: no vehicle with {t.payload} goes there")
            print(f"  point    {t.id:<14} {d:6.2f} m")
            continue
        area = frame.geom_to_xy(t.area.to_shapely())
        minx, miny, maxx, maxy = area.bounds
        gx, gy = np.meshgrid(np.arange(minx, maxx, 5.0), np.arange(miny, maxy, 5.0))
        inside = shapely.contains_xy(area, gx.ravel(), gy.ravel())
        depth = chart.depth_at(np.column_stack([gx.ravel()[inside], gy.ravel()[inside]]))
        cuts = []
        for v in able:
            rest, cut = chart.workable(area, v.min_depth_m)
            if rest.area < 1.0:
                wrong.append(f"task {t.id}: nothing left to work in for {v.id}")
            if any(k not in ("shallow", "unknown") for k in cut):
                wrong.append(f"task {t.id}'s area overlaps keep-out areas {sorted(cut)}")
            if cut:
                cuts.append(f"{v.id} leaves {', '.join(f'{k} {a:.0f} m²' for k, a in cut.items())}")
        print(f"  area     {t.id:<14} {_stats(depth)}  ({area.area:.0f} m², 5 m grid)"
              + (f"; {'; '.join(cuts)}" if cuts else ""))
    return wrong


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dune", help="DUNE's folder (default: $PIERSIDE_DUNE_DIR or ../shared/dune)")
    ap.add_argument("--check", action="store_true", help="write nothing; exit 1 if the examples are not up to date")
    a = ap.parse_args(argv)
    ini = dune_dir(a.dune) / DUNE_INI
    if not ini.is_file():
        print(f"no DUNE bathymetry at {ini} (--dune DIR)", file=sys.stderr)
        return 2
    soundings = dune_bathymetry(ini.read_text(encoding="utf-8"))
    docs = [json.loads(p.read_text(encoding="utf-8")) for p in EXAMPLES]
    box = clip_box(docs)
    areas = keep_out(box)
    print(f"{len(soundings)} soundings from {ini}; {len(areas)} keep-out areas clipped to {box}")
    status = 0
    for path, doc in zip(EXAMPLES, docs, strict=True):
        new = build(doc, areas, soundings)
        wrong = check(new)
        if wrong:
            print("\n".join(f"  NOT SENSIBLE: {w}" for w in wrong), file=sys.stderr)
            status = 1
            continue
        text = mission_json(new)
        same = path.read_text(encoding="utf-8") == text
        if a.check:
            print(f"{path.relative_to(ROOT)}: {'up to date' if same else 'OUT OF DATE'}")
            status = status or (0 if same else 1)
        elif not same:
            path.write_text(text, encoding="utf-8")
            print(f"wrote {path.relative_to(ROOT)} ({len(text.encode()) / 1e3:.0f} kB)")
        else:
            print(f"{path.relative_to(ROOT)}: unchanged")
    return status


if __name__ == "__main__":
    sys.exit(main())
