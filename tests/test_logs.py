from __future__ import annotations

import io
import json

from airspring_rt.app.logs import configure_logging


def test_json_lines() -> None:
    buf = io.StringIO()
    log = configure_logging(stream=buf, pretty=False)
    log.info("state", state="armed", mode="type1")
    log.debug("hidden")
    lines = buf.getvalue().splitlines()
    assert len(lines) == 1
    rec = json.loads(lines[0])
    assert rec["event"] == "state" and rec["state"] == "armed" and rec["level"] == "info"
    assert "timestamp" in rec
