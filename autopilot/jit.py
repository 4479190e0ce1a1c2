"""Optional compilation of the hot kernels with numba (docs/performance.md).

``jit(fn)`` is ``numba.njit(cache=True, nogil=True)(fn)`` when numba imports and the environment
variable ``UUV_AUTOPILOT_JIT`` is not ``"0"``; otherwise it is ``fn`` itself. A kernel is written
once, in the subset of Python numba compiles (floats, tuples, numpy arrays indexed element by
element, ``math``), so the fallback runs the very same code as plain Python: the same results,
only slower. ``fastmath`` stays off, so compiled and plain kernels round alike (IEEE 754 double).

Compiled code is cached on disk (``__pycache__`` beside the source, or numba's user-wide cache
when that is read-only), so only the first process after an install compiles. Modules that own
kernels warm them when their objects are built, never inside a control cycle.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

_log = logging.getLogger(__name__)

ENV_VAR = "UUV_AUTOPILOT_JIT"


def _numba_njit() -> Callable[..., Any] | None:
    if os.environ.get(ENV_VAR, "1").strip() == "0":
        return None
    try:
        import numba
    except Exception as exc:  # any failure to import means: run the plain kernels
        _log.debug("numba unavailable (%s): kernels run as plain Python", exc)
        return None
    njit: Callable[..., Any] = numba.njit
    return njit


_NJIT = _numba_njit()

ENABLED: bool = _NJIT is not None
"""True when the kernels are compiled (numba present and ``UUV_AUTOPILOT_JIT`` not ``"0"``)."""


def jit(fn: F) -> F:
    """``fn`` compiled by numba (cached, GIL released) when ``ENABLED``, else ``fn`` unchanged."""
    if _NJIT is None:
        return fn
    compiled: F = _NJIT(cache=True, nogil=True)(fn)
    return compiled


def plain(fn: Callable[..., Any]) -> Callable[..., Any]:
    """The plain-Python function behind a kernel (``fn`` itself when it is not compiled): tests
    compare the two."""
    inner: Callable[..., Any] = getattr(fn, "py_func", fn)
    return inner


def warm() -> None:
    """Compile (or load from the cache) every kernel the service flies: build the default
    service's core, whose parts warm their kernels when they are built. ``python -m autopilot.jit``
    runs it; docker/Dockerfile does at build time, so the image starts without compiling."""
    from autopilot.service.config import load_service_config
    from autopilot.service.wiring import build_autopilot

    build_autopilot(load_service_config(overrides={"recording.directory": "", "telemetry.enabled": False}))


if __name__ == "__main__":
    import time

    t0 = time.perf_counter()
    warm()
    print(f"kernels {'compiled' if ENABLED else 'not compiled (plain Python)'}: "
          f"{time.perf_counter() - t0:.2f} s")
