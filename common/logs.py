"""Structured logging, configured once in each process's ``main``.

Code logs with ``log.info("tour received", extra={"uav": 2, "length_m": 4512.0})``; the
text format appends the extras as ``key=value``, the JSON format emits one object per line
(what tests parse).
"""

from __future__ import annotations

import json
import logging
import sys
from typing import Literal, TextIO

__all__ = ["LogFormat", "configure_logging"]

LogFormat = Literal["text", "json"]

_STANDARD = set(vars(logging.makeLogRecord({}))) | {"message", "asctime"}


def _extras(record: logging.LogRecord) -> dict[str, object]:
    return {k: v for k, v in vars(record).items() if k not in _STANDARD}


class _TextFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        base = f"{self.formatTime(record, '%H:%M:%S')} {record.levelname.lower():7s} " \
               f"{record.name}: {record.getMessage()}"
        extras = " ".join(f"{k}={v}" for k, v in _extras(record).items())
        return f"{base} {extras}" if extras else base


class _JsonFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        doc: dict[str, object] = {
            "t": record.created,
            "level": record.levelname.lower(),
            "logger": record.name,
            "msg": record.getMessage(),
        }
        doc.update(_extras(record))
        if record.exc_info:
            doc["exc"] = self.formatException(record.exc_info)
        return json.dumps(doc, default=str)


def configure_logging(fmt: LogFormat = "text", level: str = "info",
                      stream: TextIO | None = None) -> None:
    """Send the ``uavcov`` loggers to ``stream`` (stderr) in the chosen format."""
    handler = logging.StreamHandler(stream or sys.stderr)
    handler.setFormatter(_JsonFormatter() if fmt == "json" else _TextFormatter())
    root = logging.getLogger("uavcov")
    root.handlers[:] = [handler]
    root.setLevel(level.upper())
    root.propagate = False
