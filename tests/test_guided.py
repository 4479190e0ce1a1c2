"""``ardusub-guided``: V_c as GUIDED velocity and yaw-rate targets, and the SITL's GUIDED emulation.

- The message on the wire (SET_POSITION_TARGET_LOCAL_NED): frame, type_mask, values, neutral,
  always finite; the achieved-wrench estimate finite and bounded.
- The configuration: with this kind the service is the vehicle's companion (its sysid, compid
  191) and asks for GUIDED; a mismatch given explicitly is refused with a clear message.
- The SITL vehicle (``sim/sitl/guided.py``) in-process: accepted from any sysid in GUIDED only,
  body frame rotated by heading, velocity target zeroed 3 s after the last one (the yaw rate kept,
  as ArduSub does), and the vehicle moves as asked.
- End to end: the SITL as a separate process at ``--speed 4`` and the service with
  ``--output ardusub-guided`` over real UDP on loopback fly the paper's circle (the kinematic gains
  of ``config/controller_guided.yaml``); the SITL's ground
  truth must lie within ``TRACK_RMS_M`` = 0.3 m RMS of the circle over mission time
  [``SETTLE_S``, ``END_S``] = [30, 60] s. The settle is longer than the MANUAL output's 15 s:
  ArduSub's velocity loop with its default gains is slow on a BlueROV2 (sim/sitl/guided.py).
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import ROOT, Processes, service_config
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.ardusub import guided as facts
from autopilot.ardusub.identity import COMPANION_COMPONENT
from autopilot.ardusub.modes import ArduSubMode
from autopilot.ardusub.outputs import GUIDED, OUTPUTS
from autopilot.config import ConfigError
from autopilot.core.output import GuidedOutput, build_output, build_output_model
from autopilot.link import encode
from autopilot.service.wiring import build_autopilot
from autopilot.state import Command
from autopilot.vehicle import load_vehicle
from sim.plant import WaterCurrent, plant_for_vehicle
from sim.sitl import build_mixer, frame_config_of
from sim.sitl.truth import load_truth
from sim.sitl.vehicle import SitlConfig, SitlVehicle

SETTLE_S = 30.0        # s of mission time: the transient (start 8.6 m off, a slow inner loop)
END_S = 60.0           # s of mission time measured up to
TRACK_RMS_M = 0.3      # m, truth vs the paper circle over [SETTLE_S, END_S]
SPEED = 4.0            # SITL simulated seconds per wall second (the 100 Hz loop at 400 Hz wall)
PHYSICS_DT = 1.0 / 200.0


def _wire(msg: mavlink2.MAVLink_message) -> mavlink2.MAVLink_message:
    """The message as the vehicle decodes it from the bytes (sysid 1, compid 191)."""
    sender = mavlink2.MAVLink(None, 1, COMPANION_COMPONENT)
    parsed = mavlink2.MAVLink(None).parse_buffer(msg.pack(sender))
    assert parsed is not None and len(parsed) == 1
    return parsed[0]


# ------------------------------------------------------------------------- the output model

def test_kind_listed_and_valid_in_guided_only() -> None:
    assert GUIDED in OUTPUTS
    out = build_output_model(GUIDED, None, 3)
    assert isinstance(out, GuidedOutput) and out.kind == GUIDED
    assert out.valid_modes == frozenset({int(ArduSubMode.GUIDED)})
    with pytest.raises(ValueError, match="build_output_model"):
        build_output(GUIDED, None, 1)  # type: ignore[arg-type]


def test_velocity_target_on_the_wire() -> None:
    out = GuidedOutput(7, allocator=None, model=load_vehicle("bluerov2"))
    sp = out.command(Command(np.array([0.12, -0.5, 0.1]), np.array([30.0, -40.0, 2.0])))
    msg = _wire(sp.message)
    assert msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    assert (msg.target_system, msg.target_component) == (7, 1)
    assert msg.coordinate_frame == mavlink2.MAV_FRAME_BODY_OFFSET_NED
    assert msg.coordinate_frame in facts.ACCEPTED_FRAMES and msg.coordinate_frame in facts.BODY_FRAMES
    mask = msg.type_mask
    assert mask == 0x5C7
    # position, acceleration and yaw ignored (every bit of their groups); velocity and yaw rate used
    assert mask & facts.POS_IGNORE == facts.POS_IGNORE and mask & facts.ACC_IGNORE == facts.ACC_IGNORE
    assert mask & facts.YAW_IGNORE and not mask & facts.VEL_IGNORE and not mask & facts.YAW_RATE_IGNORE
    assert not mask & facts.FORCE
    assert msg.vx == pytest.approx(0.12, abs=1e-6) and msg.vy == pytest.approx(-0.5, abs=1e-6)
    assert msg.yaw_rate == pytest.approx(0.1, abs=1e-6)
    assert (msg.vz, msg.x, msg.y, msg.z, msg.afx, msg.afy, msg.afz, msg.yaw) == (0.0,) * 8
    assert sp.values == pytest.approx((0.12, -0.5, 0.1), abs=1e-6)
    # the achieved wrench: the model's steady-state wrench of V_c, not the law's tau
    model = load_vehicle("bluerov2")
    expected = model.hydrodynamic_force(np.array([0.12, -0.5, 0.1]))
    assert np.allclose(sp.achieved_tau, expected)


def test_neutral_is_hold_still() -> None:
    out = GuidedOutput(1)
    msg = _wire(out.neutral().message)
    assert (msg.vx, msg.vy, msg.vz, msg.yaw_rate) == (0.0, 0.0, 0.0, 0.0)
    assert msg.type_mask == facts.VELOCITY_YAW_RATE_MASK   # a zero yaw rate, not "no yaw state"
    assert np.array_equal(out.neutral().achieved_tau, np.zeros(3))
    assert out.neutral() is out.neutral()


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_never_sends_non_finite(bad: float) -> None:
    enc = encode.velocity_target(1, 1, bad, 0.2, 0.1)
    assert enc.nonfinite and (enc.message.vx, enc.message.vy, enc.message.yaw_rate) == (0.0, 0.0, 0.0)
    out = GuidedOutput(1, model=load_vehicle("bluerov2"))
    sp = out.command(Command(np.array([bad, 0.2, 0.1]), np.array([bad, 0.0, 0.0])))
    assert np.all(np.isfinite(sp.achieved_tau)) and all(math.isfinite(v) for v in sp.values)


def test_achieved_tau_bounded_by_the_allocation() -> None:
    cfg = service_config({"output.kind": GUIDED})
    out = build_autopilot(cfg).output
    assert isinstance(out, GuidedOutput) and out.allocator is not None and out.model is not None
    sp = out.command(Command(np.array([5.0, 5.0, 3.0]), np.zeros(3)))  # far beyond the thrusters
    assert np.all(np.isfinite(sp.achieved_tau))
    assert np.all(np.abs(sp.achieved_tau) < np.abs(out.model.hydrodynamic_force(np.array([5.0, 5.0, 3.0]))))
    assert sp.thrusts.shape == (len(out.allocator.layout.thrusters),)


# ------------------------------------------------------------------------- the configuration

def test_config_follows_the_kind() -> None:
    guided = service_config({"output.kind": GUIDED})
    assert guided.link.source_system == guided.link.vehicle_sysid == 1
    assert guided.link.source_component == COMPANION_COMPONENT == 191
    assert guided.output.mode is ArduSubMode.GUIDED
    other = service_config({"output.kind": GUIDED, "mavlink.vehicle_sysid": 7})
    assert other.link.source_system == 7
    manual = service_config({})
    assert manual.link.source_system == 255 and manual.output.mode is ArduSubMode.MANUAL
    ap = build_autopilot(guided)
    assert [r.mode for r in ap.start_requests() if r.action == "set_mode"] == [int(ArduSubMode.GUIDED)]


@pytest.mark.parametrize(("overrides", "key", "words"), [
    ({"output.mode": "MANUAL"}, "output.mode", "GUIDED only"),
    ({"mavlink.source_system": 255}, "mavlink.source_system", "SYSID_MYGCS"),
    ({"mavlink.source_system": 9}, "mavlink.source_system", "vehicle's sysid 1"),
])
def test_config_mismatch_is_explained(overrides: dict[str, object], key: str, words: str) -> None:
    with pytest.raises(ConfigError) as info:
        service_config({"output.kind": GUIDED, **overrides})
    assert key in str(info.value) and words in str(info.value)


def test_explicit_matching_values_accepted() -> None:
    cfg = service_config({"output.kind": GUIDED, "output.mode": "GUIDED", "mavlink.source_system": 1})
    assert cfg.link.source_system == 1 and cfg.output.mode is ArduSubMode.GUIDED


# ------------------------------------------------------------- the SITL's GUIDED, in process

def _vehicle(mode: ArduSubMode = ArduSubMode.GUIDED) -> SitlVehicle:
    plant, layout = plant_for_vehicle("bluerov2", WaterCurrent((0.0, 0.0), 0.0, seed=0), 5.0, 0.05)
    v = SitlVehicle(plant, build_mixer(layout), SitlConfig(frame_config=frame_config_of(layout)))
    v.mode = int(mode)
    v._set_armed(True)
    return v


def _send(v: SitlVehicle, msg: mavlink2.MAVLink_message, sysid: int = 1, compid: int = 191) -> None:
    v.handle_datagram(msg.pack(mavlink2.MAVLink(None, sysid, compid)))


def _run(v: SitlVehicle, seconds: float, every: float | None = None,
         msg: mavlink2.MAVLink_message | None = None) -> None:
    next_send = 0.0
    for _ in range(round(seconds / PHYSICS_DT)):
        if msg is not None and every is not None and v.t >= next_send:
            _send(v, msg)
            next_send = v.t + every
        v.step(PHYSICS_DT)


def test_sitl_accepts_from_any_sysid_in_guided_only() -> None:
    msg = encode.velocity_target(1, 1, 0.3, 0.0, 0.0).message
    manual = _vehicle(ArduSubMode.MANUAL)
    _send(manual, msg, sysid=77)
    assert manual.guided.counters.accepted == 0 and manual.guided.counters.not_guided == 1
    v = _vehicle()
    _run(v, 0.1)
    _send(v, msg, sysid=77, compid=42)            # neither the GCS sysid nor the vehicle's
    assert v.guided.counters.accepted == 1 and v.counters.wrong_sysid == 0
    _send(v, encode.velocity_target(2, 1, 0.3, 0.0, 0.0).message)   # another vehicle's
    assert v.guided.counters.accepted == 1
    bad_frame = mavlink2.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink2.MAV_FRAME_GLOBAL_INT, facts.VELOCITY_YAW_RATE_MASK,
        0, 0, 0, 0.3, 0, 0, 0, 0, 0, 0, 0)
    _send(v, bad_frame)
    assert v.guided.counters.bad_frame == 1 and v.guided.counters.accepted == 1


def test_sitl_body_frame_rotated_by_heading() -> None:
    v = _vehicle()
    v.state = dataclasses.replace(v.state, eta=np.array([0.0, 0.0, math.pi / 2]))
    heading = float(v.state.eta[2])
    _send(v, encode.velocity_target(1, 1, 0.4, 0.0, 0.0).message)
    expected = 0.4 * np.array([math.cos(heading), math.sin(heading)])
    assert np.allclose(v.guided.vel_target, expected)        # (0, 0.4): east, facing east
    local = mavlink2.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink2.MAV_FRAME_LOCAL_NED, facts.VELOCITY_YAW_RATE_MASK,
        0, 0, 0, 0.4, 0, 0, 0, 0, 0, 0, 0)
    _send(v, local)
    assert np.allclose(v.guided.vel_target, [0.4, 0.0])      # NED as given


def test_sitl_flies_the_target_and_times_out_like_ardusub() -> None:
    v = _vehicle()
    msg = encode.velocity_target(1, 1, 0.4, 0.0, 0.05).message
    _run(v, 12.0, every=0.05, msg=msg)                 # 20 Hz targets for 12 s
    u, vv, r = (float(x) for x in v.state.nu)
    assert u > 0.25 and abs(vv) < 0.1 and r == pytest.approx(0.05, abs=0.02)
    last = v.guided.last_target_t
    assert last is not None
    _run(v, 2.9)                                       # silence, not yet 3 s
    assert np.any(v.guided.vel_target) and v.guided.counters.timeouts == 0
    _run(v, 0.2)                                       # past GUIDED_VEL_TIMEOUT_MS
    assert not np.any(v.guided.vel_target) and v.guided.counters.timeouts == 1
    assert v.t - last > facts.GUIDED_VEL_TIMEOUT_S
    # ArduSub's trap: the yaw rate target does not time out.
    assert v.guided.yaw_mode == "rate" and v.guided.yaw_rate_target == pytest.approx(0.05)
    _run(v, 8.0)
    assert abs(float(v.state.nu[0])) < 0.08            # braked to (about) a stop
    assert float(v.state.nu[2]) == pytest.approx(0.05, abs=0.02)   # still turning


def test_sitl_yaw_rate_clamped_above_only() -> None:
    v = _vehicle()
    _send(v, encode.velocity_target(1, 1, 0.0, 0.0, 3.0).message)
    assert v.guided.yaw_rate_target == pytest.approx(math.radians(facts.AUTO_YAW_SLEW_RATE_DEG_S))
    _send(v, encode.velocity_target(1, 1, 0.0, 0.0, -3.0).message)
    assert v.guided.yaw_rate_target == pytest.approx(-3.0)   # ArduSub: MIN(rate, 60 deg/s) only


def test_sitl_guided_disarmed_outputs_neutral() -> None:
    v = _vehicle()
    v._set_armed(False)
    _run(v, 1.0, every=0.05, msg=encode.velocity_target(1, 1, 0.4, 0.0, 0.0).message)
    assert np.all(v.pwm == 1500) and np.allclose(v.state.nu, 0.0)


# ------------------------------------------------------------------------ end to end, UDP

def _rms_after_settle(truth: Path, cycles: Path) -> tuple[float, float, int]:
    """RMS and max (m) of the truth's distance to the paper circle over mission time [SETTLE_S,
    END_S], cut at the service's last engaged cycle (after it the vehicle drifts)."""
    d = np.genfromtxt(cycles, delimiter=",", names=True)
    engaged = d["engaged"] > 0.5
    assert engaged.any(), "the service never engaged"
    t_engage = float(d["t"][engaged][0])
    end = min(END_S, float(d["t"][engaged][-1]) - t_engage)
    assert end > SETTLE_S + 20.0, f"engaged only until mission time {end:.1f} s"
    tr = load_truth(truth)
    tm = np.asarray(tr["t"], dtype=float) - t_engage
    err = np.hypot(np.asarray(tr["x"]) - 5.0 * np.cos(0.1 * tm),
                   np.asarray(tr["y"]) - (7.0 + 5.0 * np.sin(0.1 * tm)))
    window = err[(tm >= SETTLE_S) & (tm <= end)]
    return float(np.sqrt(np.mean(window ** 2))), float(window.max()), int(window.size)


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.timeout(120)
def test_guided_tracks_the_paper_circle_on_the_sitl(tmp_path: Path) -> None:
    truth, record, config = tmp_path / "truth.csv", tmp_path / "rec", tmp_path / "service.yaml"
    data = yaml.safe_load((ROOT / "config" / "service.yaml").read_text())
    data["control"]["gains"] = "controller_guided.yaml"   # the kinematic gains for this output
    config.write_text(yaml.safe_dump(data))
    with Processes(tmp_path) as procs:
        sitl = procs.sitl("-v", "--truth", str(truth), "--speed", str(SPEED))
        service = procs.service("--config", str(config), "--output", GUIDED, vehicle_port=sitl.port,
                                record=record, duration=15.0 + END_S / SPEED)
        service.wait_for(r"sysid 1 compid 191", 30.0)
        service.wait_for(r"engaged \S+ on paper_circle", 30.0)
        time.sleep(END_S / SPEED + 3.0)
        assert service.proc.poll() is None, f"service exited early:\n{service.text()[-2000:]}"
        assert service.stop() == 0
        assert "GUIDED" in sitl.text()
        sitl.stop()   # writes the truth log
    run = sorted(p for p in record.iterdir() if p.is_dir())[-1]
    rms, worst, n = _rms_after_settle(truth, run / "cycles.csv")
    print(f"ardusub-guided on the SITL: RMS {rms:.3f} m, max {worst:.3f} m over mission time "
          f"[{SETTLE_S:.0f}, {END_S:.0f}] s ({n} truth samples)")
    assert n > 1000
    assert rms < TRACK_RMS_M
