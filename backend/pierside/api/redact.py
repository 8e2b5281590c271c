"""Keeps tokens out of the server's logs.

Browsers cannot set headers on a WebSocket, so the console sends its token as `?token=`; uvicorn's
access and WebSocket log lines print the path with its query string. This filter rewrites those
lines with the token's value replaced, before any handler writes them.
"""

from __future__ import annotations

import logging
import re

_TOKEN_PARAM = re.compile(r"([?&]token=)[^&\s\"']*", re.IGNORECASE)
LOGGERS = ("uvicorn.access", "uvicorn.error")


class RedactTokens(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        msg = record.getMessage()
        clean = _TOKEN_PARAM.sub(r"\1[redacted]", msg)
        if clean != msg:
            record.msg, record.args = clean, None
        return True


def install() -> None:
    """Redact on uvicorn's loggers (call after uvicorn configured logging)."""
    f = RedactTokens()
    for name in LOGGERS:
        logging.getLogger(name).addFilter(f)
