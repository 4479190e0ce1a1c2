"""Logs that cannot be flooded: a per-message rate limit and truncated payloads.

A hostile or broken peer can make the same warning fire thousands of times a second ("vehicle
clock went backwards", a bad operator command), and a message may echo a payload of megabytes.
:class:`RateLimitFilter`, installed on the root handler by the command line, lets through at
most ``burst`` records of one message template (logger + format string) per ``period`` seconds,
counts what it suppressed, and says so on the next record of that template that passes:
``... (27 similar messages suppressed in the last 10 s)``. Every message is cut to ``max_chars``.
Time comes from a clock passed in (``time.monotonic`` by default), so tests drive it.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

MAX_CHARS = 500
"""The longest message written (characters); the rest is cut and its length said."""


@dataclass
class _Window:
    start: float
    passed: int = 0
    suppressed: int = 0


class RateLimitFilter(logging.Filter):
    """At most ``burst`` records per message template per ``period`` s (module docstring)."""

    def __init__(self, burst: int = 5, period: float = 10.0, max_chars: int = MAX_CHARS,
                 clock: Callable[[], float] = time.monotonic, max_templates: int = 1000) -> None:
        super().__init__()
        if burst < 1 or not period > 0 or max_chars < 20:
            raise ValueError("burst >= 1, period > 0 and max_chars >= 20 are required")
        self.burst = burst
        self.period = period
        self.max_chars = max_chars
        self.clock = clock
        self.max_templates = max_templates
        self.suppressed_total = 0
        self._windows: dict[tuple[str, str], _Window] = {}

    def filter(self, record: logging.LogRecord) -> bool:
        """Pass or drop ``record``; a passing one is truncated and may carry the dropped count."""
        now = self.clock()
        key = (record.name, str(record.msg))
        w = self._windows.get(key)
        if w is None or now - w.start >= self.period:
            dropped = w.suppressed if w is not None else 0
            if len(self._windows) >= self.max_templates and w is None:
                self._forget(now)
            w = _Window(now)
            self._windows[key] = w
            if dropped:
                self._annotate(record, f" ({dropped} similar messages suppressed in the last "
                                       f"{self.period:g} s)")
        if w.passed >= self.burst:
            w.suppressed += 1
            self.suppressed_total += 1
            return False
        w.passed += 1
        self._truncate(record)
        return True

    def _forget(self, now: float) -> None:
        """Drop the templates whose window is over (bounded memory under a flood of templates)."""
        for k in [k for k, w in self._windows.items() if now - w.start >= self.period]:
            del self._windows[k]
        if len(self._windows) >= self.max_templates:
            self._windows.clear()

    def _annotate(self, record: logging.LogRecord, suffix: str) -> None:
        record.msg = f"{record.getMessage()}{suffix}"
        record.args = None

    def _truncate(self, record: logging.LogRecord) -> None:
        text = record.getMessage()
        if len(text) > self.max_chars:
            record.msg = f"{text[:self.max_chars]}... ({len(text)} characters, cut)"
            record.args = None


def install(handler: logging.Handler | None = None, **kwargs: object) -> RateLimitFilter:
    """Put a :class:`RateLimitFilter` on ``handler`` (default: every handler of the root logger)."""
    flt = RateLimitFilter(**kwargs)  # type: ignore[arg-type]
    handlers = [handler] if handler is not None else logging.getLogger().handlers
    for h in handlers:
        h.addFilter(flt)
    return flt
