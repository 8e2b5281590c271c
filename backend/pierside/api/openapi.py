"""The OpenAPI document also names the WebSocket messages (OpenAPI has no WebSocket operations).

Each message model of `models.execution` (and the two discriminated unions, `ExecutionMessage`
and `PlanningMessage`) becomes a schema under `components.schemas`, so the console's types are
generated from the same document as the REST ones.
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from ..models.execution import MESSAGE_SCHEMAS

REF = "#/components/schemas/{model}"


def message_schemas() -> dict[str, Any]:
    """name -> JSON schema of every message and of the unions (refs into components.schemas)."""
    out: dict[str, Any] = {}
    for name, adapter in MESSAGE_SCHEMAS.items():
        schema = adapter.json_schema(ref_template=REF, mode="serialization")
        out.update(schema.pop("$defs", {}))
        out[name] = schema
    return out


def with_message_schemas(app: FastAPI) -> None:
    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            doc = get_openapi(title=app.title, version=app.version, description=app.description,
                              routes=app.routes)
            schemas = doc.setdefault("components", {}).setdefault("schemas", {})
            for name, schema in message_schemas().items():
                schemas.setdefault(name, schema)  # a model the routes answer already has the same schema
            app.openapi_schema = doc
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
