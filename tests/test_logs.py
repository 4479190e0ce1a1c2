"""Logs that cannot be flooded (autopilot/logs.py): the rate limit per message, the count of
what it suppressed, truncation of long payloads."""

from __future__ import annotations

import logging

import pytest

from autopilot.logs import RateLimitFilter

pytestmark = pytest.mark.reliability


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def captured() -> tuple[logging.Logger, list[str], RateLimitFilter, Clock]:
    clock = Clock()
    records: list[str] = []

    class Keep(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            records.append(record.getMessage())

    handler = Keep()
    flt = RateLimitFilter(burst=3, period=10.0, max_chars=100, clock=clock)
    handler.addFilter(flt)
    logger = logging.getLogger("test.logs.flood")
    logger.handlers = [handler]
    logger.propagate = False
    logger.setLevel(logging.DEBUG)
    return logger, records, flt, clock


def test_a_flood_of_one_message_is_cut_to_the_burst_and_counted(captured) -> None:
    logger, records, flt, clock = captured
    for i in range(17_460):
        logger.warning("vehicle clock went backwards (%d)", i)
    assert len(records) == 3
    assert flt.suppressed_total == 17_457
    clock.t = 10.0
    logger.warning("vehicle clock went backwards (%d)", 0)
    assert records[-1].endswith("(17457 similar messages suppressed in the last 10 s)")


def test_other_messages_are_not_held_back_by_a_flood(captured) -> None:
    logger, records, _, _ = captured
    for _ in range(100):
        logger.warning("bad command: %s", "x")
    logger.warning("link lost")
    assert records.count("link lost") == 1


def test_a_huge_payload_is_echoed_truncated(captured) -> None:
    logger, records, _, _ = captured
    logger.warning("bad command: %s", "A" * 10_000_000)
    assert len(records) == 1 and len(records[0]) < 200
    assert records[0].endswith("(10000013 characters, cut)")
