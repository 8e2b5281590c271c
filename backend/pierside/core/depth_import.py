"""Depth from what operators have, as the contract's soundings `[lon, lat, depth_m]`.

- DUNE's bathymetry (`etc/simulation/bathymetry-*.ini`, `[Bathymetry]`: a reference latitude and
  longitude in degrees and `Data = north east depth, ...` in metres from it, as DUNE's
  Simulators.Bathymetry reads it; the APDL soundings of Leixões are 13,137 of them);
- XYZ or CSV soundings: `lon lat depth` (or `lon,lat,depth`) a line, `#` comments and a header
  line of names allowed; depths positive down unless `negative_down`.

Grids (GeoTIFF, NetCDF: GEBCO, EMODnet) are read by `grid_soundings` through rasterio / xarray
when those are installed (they are optional: a pier laptop without GDAL still reads the others).
"""

from __future__ import annotations

import csv
import io
import math
import re

import numpy as np

from .geo import LocalFrame

MAX_SOUNDINGS = 200_000


class DepthFormatError(ValueError):
    """The file is not depth in a form this module reads; the message says where."""


def dune_bathymetry(text: str) -> list[tuple[float, float, float]]:
    """Soundings of a DUNE bathymetry ini file (north/east offsets from its reference point)."""
    sec = re.search(r"^\s*\[Bathymetry\]\s*$(.*?)(?=^\s*\[|\Z)", text, re.M | re.S)
    if not sec:
        raise DepthFormatError("no [Bathymetry] section")
    body = re.sub(r"#[^\n]*", "", sec.group(1))
    keys: dict[str, str] = {}
    current = None
    for line in body.splitlines():
        m = re.match(r"\s*([^=]+?)\s*=\s*(.*)$", line)
        if m:
            current = m.group(1).strip().lower()
            keys[current] = m.group(2)
        elif current is not None and line.strip():
            keys[current] += " " + line
    try:
        lat0 = float(keys["latitude (degrees)"])
        lon0 = float(keys["longitude (degrees)"])
    except (KeyError, ValueError) as e:
        raise DepthFormatError("[Bathymetry] needs 'Latitude (degrees)' and 'Longitude (degrees)'") from e
    rows = [r.split() for r in keys.get("data", "").split(",") if r.strip()]
    if not rows:
        raise DepthFormatError("[Bathymetry] has no Data")
    for i, r in enumerate(rows):
        if len(r) != 3 or not all(_number(x) for x in r):
            raise DepthFormatError(f"Data row {i + 1}: expected 'north east depth', got {' '.join(r)[:60]!r}")
    ned = np.array([[float(x) for x in r] for r in rows])
    # DUNE displaces on the WGS84 ellipsoid; an azimuthal equidistant frame at the reference point
    # agrees to millimetres over the few kilometres a bathymetry spans
    frame = LocalFrame(lon0, lat0)
    return _checked([(*frame.to_lonlat((e, n)), d) for n, e, d in ned])


def xyz_soundings(text: str, *, negative_down: bool = False) -> list[tuple[float, float, float]]:
    """Soundings of an XYZ / CSV text: lon, lat, depth per line."""
    # the delimiter is the data's, not the comments' (a '# lon, lat, depth' line over space-separated
    # numbers); a header line of names is the first line that is neither blank nor a comment
    data = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    sample = "\n".join(data[:50])
    delim = "," if sample.count(",") > sample.count(";") else ";" if ";" in sample else None
    out = []
    lines = text.splitlines() if delim is None else list(csv.reader(io.StringIO(text), delimiter=delim))
    first = True
    for k, line in enumerate(lines, 1):
        cells = line.split() if delim is None else [c.strip() for c in line]  # type: ignore[union-attr]
        cells = [c for c in cells if c]
        if not cells or cells[0].startswith("#"):
            continue
        header, first = first, False
        try:
            lon, lat, d = (float(c) for c in cells[:3])
        except ValueError:
            if header and not any(_number(c) for c in cells):  # a header line of names
                continue
            raise DepthFormatError(f"line {k}: expected 'lon lat depth', got {' '.join(cells)[:60]!r}") from None
        out.append((lon, lat, -d if negative_down else d))
    if not out:
        raise DepthFormatError("no soundings")
    return _checked(out)


def _number(c: str) -> bool:
    try:
        float(c)
    except ValueError:
        return False
    return True


def grid_soundings(path: str, *, negative_down: bool = True, step: int = 1) -> list[tuple[float, float, float]]:
    """Soundings at the cells of a GeoTIFF or NetCDF grid of elevation or depth (GEBCO and
    EMODnet publish elevation: negative down, the default). Land cells (depth <= 0) are kept: they
    make the shore shallow."""
    if path.lower().endswith((".nc", ".nc4", ".netcdf")):
        try:
            import xarray as xr
        except ImportError as e:  # pragma: no cover - optional
            raise DepthFormatError("reading NetCDF needs xarray (pip install xarray netcdf4)") from e
        ds = xr.open_dataset(path)
        var = next(v for v in ds.data_vars if ds[v].ndim == 2)
        da = ds[var]
        lat_name = next(d for d in da.dims if "lat" in d.lower() or d.lower() == "y")
        lon_name = next(d for d in da.dims if "lon" in d.lower() or d.lower() == "x")
        da = da.transpose(lat_name, lon_name)
        lats, lons, z = da[lat_name].values[::step], da[lon_name].values[::step], da.values[::step, ::step]
        LON, LAT = np.meshgrid(lons, lats)
    else:
        try:
            import rasterio
        except ImportError as e:  # pragma: no cover - optional
            raise DepthFormatError("reading GeoTIFF needs rasterio (pip install rasterio)") from e
        with rasterio.open(path) as src:
            if src.crs is not None and src.crs.to_epsg() not in (4326, None):
                raise DepthFormatError(f"the grid is in {src.crs}, not WGS84 degrees (EPSG:4326)")
            z = src.read(1)[::step, ::step].astype(float)
            if src.nodata is not None:
                z[z == src.nodata] = np.nan
            rows, cols = np.mgrid[0:src.height:step, 0:src.width:step]
            LON, LAT = rasterio.transform.xy(src.transform, rows.ravel(), cols.ravel())
            LON, LAT = np.asarray(LON).reshape(z.shape), np.asarray(LAT).reshape(z.shape)
    z = np.asarray(z, dtype=float)
    ok = np.isfinite(z)
    depth = -z if negative_down else z
    return _checked(list(zip(LON[ok].tolist(), LAT[ok].tolist(), depth[ok].tolist(), strict=True)))


def _checked(pts: list[tuple[float, float, float]]) -> list[tuple[float, float, float]]:
    if len(pts) > MAX_SOUNDINGS:
        raise DepthFormatError(f"{len(pts)} soundings: at most {MAX_SOUNDINGS} (thin the grid)")
    for i, (lon, lat, d) in enumerate(pts):
        if not (math.isfinite(lon) and math.isfinite(lat) and math.isfinite(d)):
            raise DepthFormatError(f"sounding {i}: not a number")
        if not (-180 <= lon <= 180 and -85 <= lat <= 85):
            raise DepthFormatError(f"sounding {i}: [{lon}, {lat}] is not [lon, lat] in degrees")
    return [(round(float(lon), 8), round(float(lat), 8), round(float(d), 3)) for lon, lat, d in pts]
