"""More of the console in headless Chromium against the real server: the replan proposal that
comes with a drift alert (shown as the compared plan), raster PMTiles chart layers read from a
local file (the archive is written by hand here: header, root directory, one PNG tile), and the
collapsible side panels at a laptop's 1366x768."""

from __future__ import annotations

import json
import math
import re
import struct
import zlib
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e

EXAMPLES = Path(__file__).resolve().parents[2] / "domains" / "examples"
HOME = (-8.7005, 41.1845)  # lon, lat: the console's harbour view


# ---- replan proposals ----------------------------------------------------------------------------

CLOCK = r"\d{2,}:\d{2}:\d{2}"


def test_a_drift_alert_comes_with_a_replan_proposal_to_compare(console, tmp_path):
    page = console.open().login().page
    console.import_mission(tmp_path, json.loads((EXAMPLES / "leixoes-phase1.json").read_text()))
    first = console.plan(time_limit=3)
    assert first["status"] == "solved"
    assert page.is_hidden("[data-testid=proposal]")
    # a low drift threshold in a rough sea: alerts soon, and each comes with a proposal
    page.fill("[data-testid=drift-threshold]", "20")
    page.dispatch_event("[data-testid=drift-threshold]", "change")
    page.fill("[data-testid=dispatch-time-scale]", "150")
    page.select_option("[data-testid=dispatch-sea]", "rough")
    page.fill("[data-testid=dispatch-seed]", "3")
    page.click("[data-testid=dispatch-button]")
    page.wait_for_selector("[data-testid=execution-status][data-status=running]")
    page.wait_for_selector("[data-testid=proposal]", state="visible", timeout=120_000)

    proposal = page.evaluate("window.pierside.proposal")
    assert proposal and proposal["plan_id"] != first["id"]
    text = page.inner_text("[data-testid=proposal-text]")
    assert re.fullmatch(
        rf"Replan ready: would end at {CLOCK}( \(current plan predicted {CLOCK}, (gain -?\d+ min|no gain: \d+ min later)\))?"
        r"( · the execution has ended)?", text), text
    # the server's document carries the same proposal
    doc = page.evaluate("(id) => fetch(`api/executions/${id}`).then((r) => r.json())",
                        page.evaluate("window.pierside.executionId"))
    assert doc["proposal"]["plan_id"] == proposal["plan_id"]
    # nothing was switched to: the fleet follows its plan
    assert page.evaluate("window.pierside.planId") == first["id"]

    # Show: the proposed plan is the compared plan, on the map and on the timeline from at_s
    page.click("[data-testid=proposal-show]")
    page.wait_for_function("(id) => window.pierside.comparePlanId === id", arg=proposal["plan_id"])
    assert page.evaluate("window.pierside.compareOffset") == pytest.approx(proposal["at_s"])
    page.wait_for_selector("path.route-compare", state="attached")
    page.wait_for_selector(".vis-item.cmp", state="attached")
    assert page.inner_text("[data-testid=proposal-show]") == "Hide"
    assert page.evaluate("window.pierside.planId") == first["id"]
    # Hide takes the comparison away again
    page.click("[data-testid=proposal-show]")
    page.wait_for_function("() => window.pierside.comparePlanId === null")
    assert page.locator("path.route-compare").count() == 0

    # Replan now: plans afresh from the fleet's state (a new plan, not the proposal's)
    page.fill("[data-testid=replan-time-limit]", "3")
    page.click("[data-testid=proposal-replan]")
    # the confirmation names what each vehicle gets; nothing is switched to before it
    page.click("[data-testid=replan-switch]", timeout=120_000)
    page.wait_for_selector("[data-testid=replan-plan]", timeout=120_000)
    new_plan = page.get_attribute("[data-testid=replan-plan]", "data-plan-id")
    assert new_plan and new_plan not in (first["id"], proposal["plan_id"])
    if page.get_attribute("[data-testid=execution-status]", "data-status") == "running":
        page.click("[data-testid=abort-button]")
        page.wait_for_selector("[data-testid=execution-status][data-status=aborted]")


# ---- raster PMTiles chart layers -------------------------------------------------------------------

def _png(width: int, height: int) -> bytes:
    """An RGBA PNG: a translucent magenta square with a dark frame, written with zlib alone."""
    rows = []
    for y in range(height):
        row = bytearray([0])  # filter: none
        for x in range(width):
            edge = x < 4 or y < 4 or x >= width - 4 or y >= height - 4
            row += bytes((40, 0, 60, 255) if edge else (200, 40, 160, 110))
        rows.append(bytes(row))

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 6, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"".join(rows), 9)) + chunk(
        b"IEND", b"")


def _varint(n: int) -> bytes:
    out = bytearray()
    while n >= 0x80:
        out.append((n & 0x7F) | 0x80)
        n >>= 7
    out.append(n)
    return bytes(out)


def _rotate(n: int, x: int, y: int, rx: int, ry: int) -> tuple[int, int]:
    if ry == 0:
        return (n - 1 - y, n - 1 - x) if rx != 0 else (y, x)
    return x, y


def _tile_id(z: int, x: int, y: int) -> int:
    """PMTiles v3 tile id: the tiles of the lower zooms first, then the Hilbert index (as pmtiles.js)."""
    acc = ((1 << z) * (1 << z) - 1) // 3
    a, tx, ty = z - 1, x, y
    s = 1 << a if z > 0 else 0
    while s > 0:
        rx, ry = tx & s, ty & s
        acc += ((3 * rx) ^ ry) * (1 << a)
        tx, ty = _rotate(s, tx, ty, rx, ry)
        a -= 1
        s >>= 1
    return acc


def _slippy(lon: float, lat: float, z: int) -> tuple[int, int]:
    n = 1 << z
    lat_r = math.radians(lat)
    return int((lon + 180) / 360 * n), int((1 - math.asinh(math.tan(lat_r)) / math.pi) / 2 * n)


def _nw(x: int, y: int, z: int) -> tuple[float, float]:
    n = 1 << z
    return x / n * 360 - 180, math.degrees(math.atan(math.sinh(math.pi * (1 - 2 * y / n))))


def pmtiles_v3(z: int, x: int, y: int, tile: bytes, metadata: dict) -> bytes:
    """A PMTiles v3 archive with one raster tile: 127-byte header, root directory, JSON metadata,
    tile data. No compression anywhere (internal and tile compression = 1, none)."""
    tid = _tile_id(z, x, y)
    root = _varint(1) + _varint(tid) + _varint(1) + _varint(len(tile)) + _varint(0 + 1)
    meta = json.dumps(metadata).encode()
    root_off = 127
    meta_off = root_off + len(root)
    data_off = meta_off + len(meta)
    w, n = _nw(x, y, z)
    e, s = _nw(x + 1, y + 1, z)
    header = b"PMTiles" + bytes([3]) + struct.pack(
        "<QQQQQQQQQQQ", root_off, len(root), meta_off, len(meta), 0, 0, data_off, len(tile), 1, 1, 1)
    header += bytes([1, 1, 1, 2, z, z])  # clustered, internal none, tile none, PNG, min and max zoom
    header += struct.pack("<iiii", round(w * 1e7), round(s * 1e7), round(e * 1e7), round(n * 1e7))
    header += bytes([z]) + struct.pack("<ii", round((w + e) / 2 * 1e7), round((s + n) / 2 * 1e7))
    assert len(header) == 127
    return header + root + meta + tile


def test_a_raster_pmtiles_chart_is_read_from_the_local_file(console, tmp_path):
    page = console.open().login().page
    z = 12
    x, y = _slippy(*HOME, z)
    path = tmp_path / "leixoes-scan.pmtiles"
    path.write_bytes(pmtiles_v3(z, x, y, _png(256, 256), {"name": "Leixões test scan", "attribution": "test chart"}))
    assert page.locator(".leaflet-tile").count() == 0

    with page.expect_file_chooser() as fc:
        page.click("[data-testid=import-chart]")
    fc.value.set_files(str(path))
    row = "[data-testid='chart-row-leixoes-scan.pmtiles']"
    page.wait_for_selector(row)
    assert page.get_attribute(row, "data-kind") == "pmtiles"
    assert "zoom 12–12" in page.get_attribute(row, "title")
    # the tile is drawn from a blob: URL made in the page: no request for it leaves the page
    tile = ".pmtiles-layer img.leaflet-tile-loaded[data-tile]"
    page.wait_for_selector(tile, state="attached")
    assert page.get_attribute(tile, "data-tile") == f"{z}/{x}/{y}"
    assert page.eval_on_selector(tile, "(el) => el.src.startsWith('blob:') && el.naturalWidth === 256")
    assert "test chart" in page.inner_text(".leaflet-control-attribution")

    # zoomed in past the archive's zoom, the one tile is scaled up (over-zoom), still drawn
    page.click("[data-testid=map-home]")
    page.wait_for_selector(tile, state="attached")

    # hidden and shown from the layer list
    page.uncheck("[data-testid='chart-toggle-leixoes-scan.pmtiles']")
    page.wait_for_selector(".pmtiles-layer", state="detached")
    page.check("[data-testid='chart-toggle-leixoes-scan.pmtiles']")
    page.wait_for_selector(tile, state="attached")

    # kept in this browser (IndexedDB): back after a reload
    page.reload()
    page.wait_for_selector("[data-testid=cursor-coords]")
    page.wait_for_selector(row)
    page.wait_for_selector(tile, state="attached")

    # MBTiles (SQLite) is refused in words; a broken archive is an error, not a crash
    mb = tmp_path / "chart.mbtiles"
    mb.write_bytes(b"SQLite format 3\x00" + bytes(100))
    with page.expect_file_chooser() as fc:
        page.click("[data-testid=import-chart]")
    fc.value.set_files(str(mb))
    page.wait_for_selector("[data-testid=toast-warn]:has-text('MBTiles')")
    bad = tmp_path / "broken.pmtiles"
    bad.write_bytes(b"not a pmtiles archive" * 10)
    with page.expect_file_chooser() as fc:
        page.click("[data-testid=import-chart]")
    fc.value.set_files(str(bad))
    page.wait_for_selector("[data-testid=toast-error]:has-text('not a PMTiles v3 archive')")
    assert page.locator("[data-testid='chart-row-broken.pmtiles']").count() == 0

    # removed: gone, and not back after a reload
    page.click("[data-testid='chart-remove-leixoes-scan.pmtiles']")
    page.wait_for_selector(row, state="detached")
    page.reload()
    page.wait_for_selector("[data-testid=cursor-coords]")
    page.wait_for_timeout(500)
    assert page.locator(row).count() == 0
    assert page.locator(".leaflet-tile").count() == 0


# ---- collapsible side panels -----------------------------------------------------------------------

@pytest.fixture
def laptop(console):
    console.page.set_viewport_size({"width": 1366, "height": 768})
    return console


def _map_width(page) -> float:
    return page.locator("[data-testid=map]").bounding_box()["width"]


def _svg_width(page) -> float:
    # Leaflet's SVG renderer takes the map's size on invalidateSize(): its width follows the map
    return float(page.get_attribute(".leaflet-basemap-pane svg", "width"))


def test_side_panels_collapse_with_buttons_and_keys_and_are_remembered(laptop):
    page = laptop.open().login().page
    page.wait_for_function("() => document.querySelector('[data-testid=map]').dataset.land === 'ok'")
    both = _map_width(page)
    assert both < 700  # 1366 less two sidebars
    assert page.is_visible("#left") and page.is_visible("#right")
    assert page.get_attribute("[data-testid=toggle-left]", "aria-expanded") == "true"

    page.click("[data-testid=toggle-left]")
    assert page.is_hidden("#left")
    assert page.get_attribute("[data-testid=toggle-left]", "aria-expanded") == "false"
    one = _map_width(page)
    assert one > both + 250
    page.wait_for_function("(w) => +document.querySelector('.leaflet-basemap-pane svg').getAttribute('width') >= w",
                           arg=one)

    page.locator("[data-testid=map]").click(position={"x": 300, "y": 300})  # focus off any input
    page.keyboard.press("]")
    assert page.is_hidden("#right")
    none = _map_width(page)
    assert none > one + 250
    assert none == pytest.approx(1366, abs=4)
    page.wait_for_function("(w) => +document.querySelector('.leaflet-basemap-pane svg').getAttribute('width') >= w",
                           arg=none)

    # remembered across a reload
    page.reload()
    page.wait_for_selector("[data-testid=cursor-coords]")
    assert page.is_hidden("#left") and page.is_hidden("#right")
    assert _map_width(page) == pytest.approx(none, abs=2)
    assert _svg_width(page) >= none

    # [ brings the left one back; typing in a field is no shortcut
    page.locator("[data-testid=map]").click(position={"x": 300, "y": 300})
    page.keyboard.press("[")
    assert page.is_visible("#left")
    page.fill("[data-testid=mission-name]", "")
    page.type("[data-testid=mission-name]", "a[b]")
    assert page.is_visible("#left") and page.is_hidden("#right")
    page.click("[data-testid=toggle-right]")
    assert page.is_visible("#right")
    assert _map_width(page) == pytest.approx(both, abs=2)
    assert json.loads(page.evaluate("localStorage.getItem('pierside.panels')")) == {"left": False, "right": False}
