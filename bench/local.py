"""What the benchmarks share: a free loopback port, percentiles, and the real server run locally.

`LocalServer` starts `python -m pierside.api` on 127.0.0.1 (a free port, the given data dir, an
operator token, SQLite: never a PostgreSQL URL from the environment), in its own session so the
whole group is stopped by its id, and waits for `/api/health`.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def write_section(path: Path, section: str, body: list[str]) -> None:
    """Replaces (or appends) a benchmark's section (a '## ' heading and what follows) of a markdown file."""
    text = path.read_text() if path.exists() else ""
    block = "\n".join([section, "", *body, ""]) + "\n"
    start = text.find(section)
    if start < 0:
        text = text.rstrip("\n") + "\n\n" + block
    else:
        nxt = text.find("\n## ", start + len(section))
        text = text[:start] + block + (text[nxt + 1:] if nxt >= 0 else "")
    path.write_text(text)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pct(xs: list[float], p: float) -> float:
    """The p-th percentile (nearest rank) of xs; NaN for none."""
    if not xs:
        return float("nan")
    xs = sorted(xs)
    return xs[min(len(xs) - 1, max(0, round(p / 100 * (len(xs) - 1))))]


class LocalServer:
    """The real server on 127.0.0.1; `env` adds settings (PIERSIDE_*); stopped by its id."""

    def __init__(self, data: Path, token: str, log: Path, env: dict[str, str] | None = None,
                 timeout_s: float = 60.0) -> None:
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"  # no trailing slash: paths start with one
        full = {**os.environ, "PIERSIDE_HOST": "127.0.0.1", "PIERSIDE_PORT": str(self.port),
                "PIERSIDE_DATA_DIR": str(data), "PIERSIDE_OPERATOR_TOKEN": token, **(env or {})}
        full.pop("PIERSIDE_DATABASE_URL", None)
        self.log = open(log, "wb")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen([sys.executable, "-m", "pierside.api"], cwd=ROOT, env=full, stdout=self.log,
                                     stderr=subprocess.STDOUT, start_new_session=True)
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            if self.proc.poll() is not None:
                self.log.close()
                raise SystemExit(f"the server exited with {self.proc.returncode}: see {log}")
            with contextlib.suppress(OSError), urllib.request.urlopen(self.base + "/api/health", timeout=2) as r:
                if r.status == 200:
                    return
            time.sleep(0.2)
        self.stop()
        raise SystemExit(f"the server did not come up within {timeout_s:g} s: see {log}")

    def stop(self) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGTERM)
        try:
            self.proc.wait(15)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(15)
        self.log.close()
