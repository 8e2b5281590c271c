"""`python -m pierside.api`: serve the console and the API on the contract's settings."""

from __future__ import annotations

import uvicorn

from ..config import load_settings
from .app import create_app


def main() -> None:
    settings = load_settings()
    if settings.token_generated:
        print(f"Pierside operator token (generated, kept in {settings.data_dir}/operator-token): "
              f"{settings.operator_token}", flush=True)
    else:
        print(f"Pierside operator token: {settings.operator_token}", flush=True)
    print(f"Serving the console on http://{settings.host}:{settings.port}", flush=True)
    uvicorn.run(create_app(settings), host=settings.host, port=settings.port, log_level="info",
                ws_max_size=1024 * 1024)


if __name__ == "__main__":
    main()
