"""Optional compilation of the hot kernels with numba (docs/performance.md).

``jit(fn)`` is ``numba.njit(cache=True, nogil=True)(fn)`` when numba imports and the environment
variable ``UUV_AUTOPILOT_JIT`` is not ``"0"``; otherwise it is ``fn`` itself. A kernel is written
once, in the subset of Python numba compiles (floats, tuples, numpy arrays indexed element by
element, ``math``), so the fallback runs the very same code as plain Python: the same results,
only slower. ``fastmath`` stays off, so compiled and plain kernels round alike (IEEE 754 double).

Compiled code is cached on disk, so only the first process after a change compiles. numba keys
its cache on the file of the kernel alone: a cached kernel that calls a changed kernel of another
file would be stale. So the cache lives in a folder named by a digest of every source that holds
kernels (``<user cache>/uuv-autopilot/numba-<digest>``; ``NUMBA_CACHE_DIR`` set by the user
wins): any change of a kernel's source starts a fresh cache. Where that folder is not writable,
numba falls back to ``__pycache__`` beside the source, then to its own user-wide cache. Modules
that own kernels warm them when their objects are built, never inside a control cycle.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import os
from collections.abc import Callable
from pathlib import Path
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
    if not os.environ.get("NUMBA_CACHE_DIR"):
        numba.config.CACHE_DIR = str(cache_folder())  # type: ignore[attr-defined]
    njit: Callable[..., Any] = numba.njit
    return njit


def source_digest() -> str:
    """A digest of where this package is and of the sources that hold kernels (those importing
    this module) in the ``autopilot`` and ``sim`` packages, this module included (12 hex digits)."""
    here = Path(__file__).resolve().parent
    h = hashlib.sha256(str(here).encode())  # numba's cache entries are per source path too
    for package in (here, here.parent / "sim"):
        if not package.is_dir():
            continue
        for path in sorted(package.rglob("*.py")):
            text = path.read_bytes()
            if b"autopilot.jit import" in text or path.name == "jit.py":
                h.update(str(path.relative_to(package.parent)).encode())
                h.update(text)
    return h.hexdigest()[:12]


def cache_folder() -> Path:
    """Where the compiled kernels of this version of the sources are cached (module docstring)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "uuv-autopilot" / f"numba-{source_digest()}"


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


WARM_MARK = "warmed"
"""The file ``warm`` leaves in ``cache_folder()`` once every kernel is in the cache."""


def warm() -> None:
    """Compile (or load from the cache) every kernel the service and the SITL fly: build the
    default service's core, whose parts warm their kernels when they are built, and import the
    plant's. ``python -m autopilot.jit`` runs it; docker/Dockerfile does at build time, so the
    image starts without compiling; ``demo`` does when the cache is cold (``is_warm``)."""
    import sim.plant  # noqa: F401  (its kernel is warmed at import)
    from autopilot.service.config import load_service_config
    from autopilot.service.wiring import build_autopilot

    build_autopilot(load_service_config(overrides={"recording.directory": "", "telemetry.enabled": False}))
    if ENABLED and not os.environ.get("NUMBA_CACHE_DIR"):
        # A read-only cache folder: numba fell back to another one, there is nothing to mark.
        with contextlib.suppress(OSError):
            (cache_folder() / WARM_MARK).touch()


def is_warm() -> bool:
    """True when nothing needs compiling: the kernels are not compiled at all, or ``warm`` has
    filled this version's cache (with ``NUMBA_CACHE_DIR`` set, the user's cache is trusted)."""
    if not ENABLED or os.environ.get("NUMBA_CACHE_DIR"):
        return True
    return (cache_folder() / WARM_MARK).exists()


if __name__ == "__main__":
    import time

    t0 = time.perf_counter()
    warm()
    print(f"kernels {'compiled' if ENABLED else 'not compiled (plain Python)'}: "
          f"{time.perf_counter() - t0:.2f} s")
