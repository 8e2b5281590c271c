"""The console's API types (frontend/src/api/schema.d.ts) are generated from the server's
OpenAPI document: regenerating them from the server as it is now must give the checked-in file.
A field renamed in a server model without `make api-types` fails here."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from requirements import TYPES_GENERATOR as GENERATOR
from requirements import require

from pierside.api.openapi_dump import openapi_json

ROOT = Path(__file__).resolve().parents[1]
FRONTEND = ROOT / "frontend"
SCHEMA = FRONTEND / "src" / "api" / "schema.d.ts"


def _generate(openapi: str, tmp_path: Path) -> str:
    src = tmp_path / "openapi.json"
    out = tmp_path / "schema.d.ts"
    src.write_text(openapi)
    # the same command as `npm run gen:api` (package.json), on a temporary file
    subprocess.run([str(GENERATOR), str(src), "-o", str(out)], cwd=FRONTEND, check=True, capture_output=True,
                   timeout=120)
    return out.read_text()


def test_generated_types_match_the_server(tmp_path: Path) -> None:
    require("console-tools")
    generated = _generate(openapi_json(), tmp_path)
    assert generated == SCHEMA.read_text(), (
        "frontend/src/api/schema.d.ts differs from the server's OpenAPI document: run make api-types")


def test_a_renamed_server_field_is_caught(tmp_path: Path) -> None:
    require("console-tools")
    doc = json.loads(openapi_json())
    plan = doc["components"]["schemas"]["PlanDocument"]
    plan["properties"]["makespan_seconds"] = plan["properties"].pop("makespan_s")
    generated = _generate(json.dumps(doc), tmp_path)
    assert "makespan_seconds" in generated
    assert generated != SCHEMA.read_text()
