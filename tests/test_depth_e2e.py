"""End to end in depth (issue 11): the 6-DOF SITL vehicle and the service as processes on
loopback, lock-stepped, flying the helix's dive in both depth modes; tracking measured on the
SITL's truth.

Bounds: after the dive's first 8 s of mission time, every truth depth lies within
``DEPTH_BOUND_M`` of the service's depth reference, in ``4dof`` (the service achieves ~0.03 m)
and, in ``depth-hold``, an RMSE under 0.02 m once the dive has settled (after 20 s: ArduSub's
ALT_HOLD holds the depth; the service's climb-rate sticks go through the same stick arithmetic as
the SITL's, ``autopilot/ardusub/sticks.py``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import ROOT, Processes

from sim.sitl.truth import load_truth

pytestmark = [pytest.mark.integration, pytest.mark.slow]

VEHICLE_S = 30.0        # s of vehicle time flown, lock-stepped (the SITL stops itself there)
DEPTH_BOUND_M = 0.15    # m, truth depth vs the reference after the first 8 s of the dive


def _config(tmp: Path, mode: str) -> Path:
    data = yaml.safe_load((ROOT / "config" / "service.yaml").read_text())
    data["control"]["depth"] = mode
    data["mission"]["path"] = "helix"
    path = tmp / f"service_{mode}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _fly(tmp_path: Path, mode: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mission time s, depth reference m, truth depth m) of the engaged cycles."""
    truth = tmp_path / "truth.csv"
    record = tmp_path / "rec"
    with Processes(tmp_path) as procs:   # lock-stepped: the same flight whatever the machine's load
        sitl = procs.sitl("--duration", str(VEHICLE_S), "--depth", "0.0", "--truth", str(truth),
                          lockstep=True)
        service = procs.service("--config", str(_config(tmp_path, mode)), vehicle_port=sitl.port,
                                record=record, duration=180.0, lockstep=True)
        assert sitl.proc.wait(timeout=150.0) == 0   # at its --duration of vehicle time
        assert service.stop() == 0, service.stderr_text()
    run = sorted(p for p in record.iterdir() if p.is_dir())[-1]
    d = np.genfromtxt(run / "cycles.csv", delimiter=",", names=True)
    engaged = d[d["engaged"] > 0]
    assert len(engaged) > 100, "the service never flew"
    tr = load_truth(truth)
    z_true = np.interp(engaged["t"], tr["t"], tr["depth"])
    return engaged["t"] - engaged["t"][0], engaged["z_ref"], z_true


def test_4dof_dives_on_the_reference(tmp_path: Path) -> None:
    tm, z_ref, z_true = _fly(tmp_path, "4dof")
    late = tm > 8.0
    assert np.any(late)
    assert np.max(np.abs(z_ref[late] - z_true[late])) < DEPTH_BOUND_M
    assert z_true[-1] > 1.5


def test_depth_hold_dives_on_the_reference_in_alt_hold(tmp_path: Path) -> None:
    tm, z_ref, z_true = _fly(tmp_path, "depth-hold")
    # ArduSub's own depth loop overshoots the dive by up to ~0.3 m (its climb-rate slew and accel
    # PID); once at 2 m (the demo's settle time, 20 s) the reference is held.
    late = tm > 20.0
    assert np.any(late) and np.all(np.isfinite(z_ref))
    err = z_ref[late] - z_true[late]
    print(f"depth-hold after 20 s: RMSE {np.sqrt(np.mean(err ** 2)):.3f} m, mean {np.mean(err):+.3f} m "
          f"(+: shallower than the reference), max |err| {np.max(np.abs(err)):.3f} m")
    assert float(np.sqrt(np.mean(err ** 2))) < 0.02 and np.max(np.abs(err)) < 0.05
    assert z_true[-1] > 1.5
