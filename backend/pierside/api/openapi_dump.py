"""`python -m pierside.api.openapi_dump`: print the server's OpenAPI document as JSON.

The console's API types (`frontend/src/api/schema.d.ts`) are generated from this output
(`make api-types`). The app is built but its lifespan is not run, so nothing is opened or
written: no store, no data directory, no token file."""

from __future__ import annotations

import json
import sys

from ..config import Settings
from .app import create_app


def openapi_json() -> str:
    """The OpenAPI document (fields in the models' order, as the generated types show them)."""
    app = create_app(Settings(operator_token="openapi-dump"))
    return json.dumps(app.openapi(), indent=2, ensure_ascii=False) + "\n"


def main() -> None:
    sys.stdout.write(openapi_json())


if __name__ == "__main__":
    main()
