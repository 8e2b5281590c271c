"""`python -m pierside.api`: serve the console and the API on the contract's settings."""

from __future__ import annotations

import uvicorn

from ..config import load_settings
from . import redact
from .app import create_app


def main() -> None:
    settings = load_settings()
    # the token is a secret: it is shown once, when it is made (nobody else knows it then), and never
    # when it was given, because logs are kept, shipped and read by others
    if settings.token_source == "generated":
        print(f"Pierside operator token (generated, kept in {settings.data_dir}/operator-token): "
              f"{settings.operator_token}", flush=True)
    elif settings.token_source == "file":
        print(f"Pierside operator token: the one kept in {settings.data_dir}/operator-token", flush=True)
    else:
        print("Pierside operator token: from PIERSIDE_OPERATOR_TOKEN", flush=True)
    print(f"Serving the console on http://{settings.host}:{settings.port}", flush=True)
    config = uvicorn.Config(create_app(settings), host=settings.host, port=settings.port, log_level="info",
                            ws_max_size=1024 * 1024)
    redact.install()  # after uvicorn.Config: it configures the loggers
    uvicorn.Server(config).run()


if __name__ == "__main__":
    main()
