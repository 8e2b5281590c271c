"""The outside parts some tests need, and what happens when one is missing.

A test that needs a part calls `require(part)` as its first line (or uses the fixture of the
same name). Where the part is missing the whole test is skipped with the reason, before any
assertion runs; under CI (CI=true) a missing part is a failure instead, naming the part.
`make test` ends with pytest's summary of every skip and its reason (`-ra`).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("PIERSIDE_SHARED_DIR", ROOT.parent / "shared"))
CONTRACT = Path(os.environ.get("PIERSIDE_CONTRACT_DIR", SHARED / "contract"))
DUNE_DIR = Path(os.environ.get("PIERSIDE_DUNE_DIR", SHARED / "dune"))
CHROMIUM = Path("/usr/bin/chromium")
PARTS = ("checker", "dune", "chromium", "console", "console-tools", "postgresql")
CONSOLE_DIST = ROOT / "frontend" / "dist"
TYPES_GENERATOR = ROOT / "frontend" / "node_modules" / ".bin" / "openapi-typescript"


def in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


def _postgres() -> str | None:
    import glob

    if glob.glob("/usr/lib/postgresql/*/bin/initdb") or shutil.which("initdb"):
        return None
    return "PostgreSQL's server binaries (initdb, pg_ctl) are not installed"


def _missing(part: str) -> str | None:
    """Why `part` is missing, or None when it is there."""
    if part == "checker":
        p = CONTRACT / "check_plan.py"
        return None if p.is_file() else f"the contract's checker is not at {p}"
    if part == "dune":
        p = DUNE_DIR / "start-dune"
        return None if p.is_file() and (DUNE_DIR / "bin" / "dune").is_file() else f"DUNE is not at {DUNE_DIR}"
    if part == "chromium":
        if not CHROMIUM.is_file():
            return f"Chromium is not at {CHROMIUM} (apt-get install chromium)"
        import importlib.util

        if importlib.util.find_spec("playwright") is None:
            return "the playwright package is not installed (make setup)"
        return None
    if part == "console":
        p = CONSOLE_DIST / "index.html"
        return None if p.is_file() else f"the console is not built at {p.parent} (make frontend)"
    if part == "console-tools":
        p = TYPES_GENERATOR
        return None if p.is_file() else f"the console's tools are not installed ({p} is missing: make setup)"
    if part == "postgresql":
        return _postgres()
    raise ValueError(f"unknown part {part!r}")


def require(part: str) -> None:
    """Skip the calling test (fail it under CI) when `part` is missing: one of PARTS."""
    why = _missing(part)
    if why is None:
        return
    if in_ci():
        pytest.fail(f"required part missing under CI: {part}: {why}", pytrace=False)
    pytest.skip(f"{part}: {why}")
