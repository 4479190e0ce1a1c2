"""The compiled kernels and their plain-Python fallback (autopilot/jit.py, docs/performance.md).

The fallback is the same kernel source run by the interpreter: a machine without numba (or with
``UUV_AUTOPILOT_JIT=0``) must fly the same numbers as one with it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT

pytestmark = pytest.mark.slow

SCRIPT = ROOT / "tests" / "scripts" / "jit_flight.py"


def _fly(tmp_path: Path, name: str, jit: str) -> dict[str, object]:
    out = tmp_path / f"{name}.json"
    env = {**os.environ, "UUV_AUTOPILOT_JIT": jit, "PYTHONPATH": str(ROOT)}
    subprocess.run([sys.executable, str(SCRIPT), str(out)], env=env, cwd=ROOT, check=True, timeout=240)
    data: dict[str, object] = json.loads(out.read_text(encoding="utf-8"))
    return data


def test_the_switch_turns_compilation_off_and_numba_is_used_when_present(tmp_path: Path) -> None:
    code = "import autopilot.jit as j; print(j.ENABLED)"
    off = subprocess.run([sys.executable, "-c", code], env={**os.environ, "UUV_AUTOPILOT_JIT": "0"},
                         cwd=ROOT, capture_output=True, text=True, check=True, timeout=60)
    assert off.stdout.strip() == "False"
    try:
        import numba  # noqa: F401
    except ImportError:
        pytest.skip("numba is not installed on this platform (the fallback is what runs)")
    on = subprocess.run([sys.executable, "-c", code], env={**os.environ, "UUV_AUTOPILOT_JIT": "1"},
                        cwd=ROOT, capture_output=True, text=True, check=True, timeout=60)
    assert on.stdout.strip() == "True"


def test_the_plain_python_fallback_flies_the_same_numbers_as_the_compiled_kernels(tmp_path: Path) -> None:
    """The service's core (estimator, law, allocation, MANUAL_CONTROL output) on noisy MAVLink-rate
    measurements, and a batch of the law, flown compiled and plain: the same states, wrenches and
    estimates (to 1e-9 relative; in practice equal, as no fast-math is used)."""
    compiled = _fly(tmp_path, "compiled", "1")
    plain = _fly(tmp_path, "plain", "0")
    assert plain["enabled"] is False
    for part in ("single", "batch"):
        a, b = compiled[part], plain[part]
        assert isinstance(a, dict) and isinstance(b, dict)
        for key in a:
            x, y = np.asarray(a[key]), np.asarray(b[key])
            assert x.shape == y.shape and x.size > 0 and np.all(np.isfinite(x))
            np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-9, err_msg=f"{part}/{key}")
