"""Structured logs: structlog, JSON lines on stderr (journald takes them under systemd),
console-pretty on a terminal. One event per state change, trip, refusal, command and consumer
drop — nothing per cycle — and only ever from the consumer thread, never the control loop.
"""

from __future__ import annotations

import logging
import sys
from typing import Any, TextIO

import structlog


def configure_logging(
    *, level: str = "info", stream: TextIO | None = None, pretty: bool | None = None
) -> Any:
    """Configure structlog once for the process; returns a bound logger."""
    out = stream if stream is not None else sys.stderr
    if pretty is None:
        pretty = out.isatty()
    renderer: Any = (
        structlog.dev.ConsoleRenderer(colors=False)
        if pretty
        else structlog.processors.JSONRenderer()
    )
    structlog.configure(
        processors=[
            structlog.processors.add_log_level,
            structlog.processors.TimeStamper(fmt="iso", utc=True),
            structlog.processors.format_exc_info,
            renderer,
        ],
        wrapper_class=structlog.make_filtering_bound_logger(
            logging.getLevelNamesMapping()[level.upper()]
        ),
        logger_factory=structlog.PrintLoggerFactory(out),
        cache_logger_on_first_use=False,
    )
    return structlog.get_logger("airspringd")
