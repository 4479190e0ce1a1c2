"""The service's configuration (config/service.yaml, autopilot/service_config.py): every bad key or
value stops the start with a ConfigError naming the file and the key; command-line flags of
``run`` override the file."""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path
from typing import Any

import pytest

from autopilot.ardusub.modes import ArduSubMode
from autopilot.config import ConfigError, config_file
from autopilot.service import cli as service_cli
from autopilot.service.config import load_service_config

KEY_HEX = "c3" * 32


@pytest.fixture()
def service_yaml(tmp_path: Path) -> Path:
    """A copy of the bundled service.yaml, so errors must name this file."""
    path = tmp_path / "my-service.yaml"
    shutil.copy(config_file("service.yaml"), path)
    return path


def test_bundled_config_loads_with_the_documented_defaults() -> None:
    cfg = load_service_config()
    assert cfg.source.endswith("service.yaml")
    assert cfg.vehicle == "bluerov2"
    assert cfg.rate == 100.0 and cfg.state_timeout == 0.5
    assert cfg.link.url == "udpout:127.0.0.1:14550"
    assert cfg.link.source_system == 255 and cfg.link.source_component == 191
    assert cfg.output.kind == "ardusub-manual" and cfg.output.mode is ArduSubMode.MANUAL
    assert cfg.telemetry.listen == ("tcp/127.0.0.1:7447",) and cfg.telemetry.mode == "peer"
    assert cfg.mission_path == "paper_circle" and cfg.mission_frame == "absolute"
    assert cfg.link.signing_key is None
    assert cfg.cpu_wake_latency is None   # no PM QoS request unless asked for


# (dotted key to set, value, the key the error must name)
BAD: list[tuple[str, Any, str]] = [
    ("vehicel", "bluerov2", "vehicel"),                               # unknown top-level key
    ("vehicle", "submarine_x", "vehicle"),
    ("vehicle", 3, "vehicle"),
    ("mavlink.url", "tcp:127.0.0.1:5760", "mavlink.url"),
    ("mavlink.url", "udpout:127.0.0.1:0", "mavlink.url"),
    ("mavlink.url", "udpin:127.0.0.1:port", "mavlink.url"),
    ("mavlink.source_system", 0, "mavlink.source_system"),
    ("mavlink.source_system", 256, "mavlink.source_system"),
    ("mavlink.source_system", "255", "mavlink.source_system"),
    ("mavlink.source_component", -1, "mavlink.source_component"),
    ("mavlink.vehicle_sysid", True, "mavlink.vehicle_sysid"),
    ("mavlink.vehicle_sysid", 300, "mavlink.vehicle_sysid"),
    ("mavlink.heartbeat_timeout", -1.0, "mavlink.heartbeat_timeout"),
    ("mavlink.link_timeout", 0.0, "mavlink.link_timeout"),
    ("mavlink.link_timeout", float("nan"), "mavlink.link_timeout"),
    ("mavlink.streams.ATTITUDE", -5.0, "mavlink.streams.ATTITUDE"),
    ("mavlink.streams.ATTITUDE", "fast", "mavlink.streams.ATTITUDE"),
    ("mavlink.streams.NOT_A_MESSAGE", 10.0, "mavlink.streams.NOT_A_MESSAGE"),
    ("mavlink.signing", {"key_hex": "abc"}, "mavlink.signing.key_hex"),
    ("mavlink.signing", {"key_hex": KEY_HEX, "passphrase": "x"}, "mavlink.signing.passphrase"),
    ("mavlink.signing", {"key_hex": KEY_HEX, "colour": 1}, "mavlink.signing.colour"),
    ("mavlink.signing", {"key_hex": KEY_HEX, "allow_unsigned": ["NOPE"]},
     "mavlink.signing.allow_unsigned"),
    ("mavlink.qeue_size", 10, "mavlink.qeue_size"),
    ("mavlink", [1, 2], "mavlink"),
    ("control.rate", 0.0, "control.rate"),
    ("control.rate", 5000.0, "control.rate"),
    ("control.rate", "100 Hz", "control.rate"),
    ("control.rate", float("inf"), "control.rate"),
    ("control.controller", "XX+YY", "control.controller"),
    ("control.controller", 7, "control.controller"),
    ("control.ratee", 100.0, "control.ratee"),
    ("output.kind", "ardusub-servo", "output.kind"),
    ("output.pilot_gain", 2.0, "output.pilot_gain"),
    ("output.pilot_gain", 0.0, "output.pilot_gain"),
    ("output.passthrough_channels", [0, 10], "output.passthrough_channels"),
    ("output.passthrough_channels", [9, 19], "output.passthrough_channels"),
    ("output.passthrough_channels", "9,10", "output.passthrough_channels"),
    ("output.mode", "FLY", "output.mode"),
    ("output.arm", "yes", "output.arm"),
    ("output.disarm_on_exit", 1, "output.disarm_on_exit"),
    ("output.gain", 0.5, "output.gain"),
    ("mission.path", "no_such_path", "mission.path"),
    ("mission.frame", "body", "mission.frame"),
    ("mission.speed", 1.0, "mission.speed"),
    ("safety.state_timeout", 0.0, "safety.state_timeout"),
    ("safety.state_timeout", "soon", "safety.state_timeout"),
    ("safety.geofence.x", [10.0, -10.0], "safety.geofence.x"),
    ("safety.geofence.y", [1.0], "safety.geofence.y"),
    ("safety.geofence.enabled", "on", "safety.geofence.enabled"),
    ("safety.geofence.z", [0.0, 1.0], "safety.geofence.z"),
    ("safety.watchdog", 1.0, "safety.watchdog"),
    ("telemetry.enabled", "true", "telemetry.enabled"),
    ("telemetry.mode", "satellite", "telemetry.mode"),
    ("telemetry.listen", ["localhost"], "telemetry.listen"),
    ("telemetry.listen", "tcp/127.0.0.1:7447", "telemetry.listen"),
    ("telemetry.connect", [5], "telemetry.connect"),
    ("telemetry.encoding", "xml", "telemetry.encoding"),
    ("telemetry.prefix", "uuv/*", "telemetry.prefix"),
    ("telemetry.queue_size", 0, "telemetry.queue_size"),
    ("telemetry.tls", "cert.pem", "telemetry.tls"),
    ("telemetry.multicast", True, "telemetry.multicast"),
    ("recording.directory", 5, "recording.directory"),
    ("recording.tlog", "no", "recording.tlog"),
    ("recording.cycle_log", None, "recording.cycle_log"),
    ("recording.format", "npz", "recording.format"),
    ("control.cpu_wake_latency", -1e-6, "control.cpu_wake_latency"),
    ("control.cpu_wake_latency", "0", "control.cpu_wake_latency"),
    ("control.cpu_wake_latency", float("nan"), "control.cpu_wake_latency"),
]


@pytest.mark.parametrize(("dotted", "value", "key"), BAD, ids=[f"{d}={v!r}" for d, v, _ in BAD])
def test_bad_key_or_value_names_file_and_key(service_yaml: Path, dotted: str, value: Any, key: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_service_config(service_yaml, {dotted: value})
    err = info.value
    assert err.source == str(service_yaml), str(err)
    assert err.key == key, str(err)
    assert err.problem
    assert str(service_yaml) in str(err) and key in str(err)


def test_bad_value_written_in_the_file_names_file_and_key(service_yaml: Path) -> None:
    text = service_yaml.read_text().replace("rate: 100.0", "rate: -3")
    service_yaml.write_text(text)
    with pytest.raises(ConfigError, match=r"my-service\.yaml: control\.rate: expected"):
        load_service_config(service_yaml)


def test_broken_yaml_and_missing_file_name_the_file(tmp_path: Path) -> None:
    broken = tmp_path / "broken.yaml"
    broken.write_text("control: {rate: [1, 2\n")
    with pytest.raises(ConfigError) as info:
        load_service_config(broken)
    assert info.value.source == str(broken) and info.value.key == "<file>"
    with pytest.raises(ConfigError) as info:
        load_service_config(tmp_path / "absent.yaml")
    assert info.value.source == str(tmp_path / "absent.yaml")


def test_a_referenced_file_that_is_missing_is_named(service_yaml: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as info:
        load_service_config(service_yaml, {"control.gains": str(tmp_path / "no-gains.yaml")})
    assert "no-gains.yaml" in str(info.value)


def test_valid_overrides_change_exactly_their_keys(service_yaml: Path) -> None:
    cfg = load_service_config(service_yaml, {"control.rate": 200.0, "safety.state_timeout": 0.25,
                                             "mavlink.signing": {"passphrase": "sea"},
                                             "safety.geofence": {"enabled": True, "x": [-5, 5],
                                                                 "y": [-6, 6]}})
    assert cfg.rate == 200.0 and cfg.state_timeout == 0.25
    assert cfg.link.signing_key is not None and len(cfg.link.signing_key) == 32
    assert cfg.geofence.enabled and (cfg.geofence.x_min, cfg.geofence.y_max) == (-5.0, 6.0)
    assert cfg.controller == load_service_config(service_yaml).controller


# ------------------------------------------------------------------------------ command line

def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    service_cli.add_arguments(parser)
    return parser.parse_args(argv)


def test_flags_override_the_file(service_yaml: Path) -> None:
    text = service_yaml.read_text()
    text = text.replace("controller: BB+BSMC", "controller: CB+SMC").replace("frame: absolute",
                                                                             "frame: absolute")
    service_yaml.write_text(text)
    assert load_service_config(service_yaml).controller == "CB+SMC"
    args = parse(["--config", str(service_yaml), "--vehicle-address", "127.0.0.1:14660",
                  "--controller", "CB+SAT", "--mission", "paper_straight", "--frame", "relative",
                  "--output", "ardusub-rc", "--vehicle", "bluerov2_heavy",
                  "--zenoh-listen", "tcp/127.0.0.1:17001", "--zenoh-listen", "tcp/127.0.0.1:17002",
                  "--zenoh-connect", "tcp/127.0.0.1:7448", "--signing-key", KEY_HEX, "--record", ""])
    cfg = load_service_config(args.config, service_cli.overrides_from_args(args))
    assert cfg.source == str(service_yaml)
    assert cfg.link.url == "udpout:127.0.0.1:14660"
    assert cfg.controller == "CB+SAT"
    assert cfg.mission_path == "paper_straight" and cfg.mission_frame == "relative"
    assert cfg.output.kind == "ardusub-rc"
    assert cfg.vehicle == "bluerov2_heavy" and cfg.telemetry.prefix == "uuv/bluerov2_heavy"
    assert cfg.telemetry.listen == ("tcp/127.0.0.1:17001", "tcp/127.0.0.1:17002")
    assert cfg.telemetry.connect == ("tcp/127.0.0.1:7448",)
    assert cfg.link.signing_key == bytes.fromhex(KEY_HEX)
    assert cfg.recording_dir == ""
    # what no flag touched comes from the file
    assert cfg.rate == 100.0 and cfg.output.pilot_gain == 0.5


def test_listen_flag_binds_and_no_telemetry_disables(service_yaml: Path) -> None:
    args = parse(["--config", str(service_yaml), "--listen", "127.0.0.1:0", "--no-telemetry"])
    cfg = load_service_config(args.config, service_cli.overrides_from_args(args))
    assert cfg.link.url == "udpin:127.0.0.1:0"
    assert cfg.telemetry.enabled is False


@pytest.mark.parametrize(("argv", "key"), [
    (["--vehicle-address", "nohost"], "mavlink.url"),
    (["--signing-key", "1234"], "mavlink.signing.key_hex"),
    (["--controller", "PID"], "control.controller"),
    (["--mission", "no_such_path"], "mission.path"),
    (["--vehicle", "no_such_vehicle"], "vehicle"),
    (["--zenoh-listen", "localhost"], "telemetry.listen"),
])
def test_bad_flag_is_reported_with_file_and_key(service_yaml: Path, argv: list[str], key: str,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    args = parse(["--config", str(service_yaml), *argv])
    with pytest.raises(ConfigError) as info:
        load_service_config(args.config, service_cli.overrides_from_args(args))
    assert info.value.key == key and info.value.source == str(service_yaml)
    # `uuv-autopilot run` prints it and exits 2 without starting anything
    assert service_cli.run(args) == 2
    err = capsys.readouterr().err
    assert "configuration error" in err and str(service_yaml) in err and key in err


def test_load_yaml_hands_out_copies_and_reads_an_edited_file_anew(tmp_path):
    from autopilot.config import load_yaml
    path = tmp_path / "gains.yaml"
    path.write_text("kinematic:\n  k_a: 1.0\n")
    first = load_yaml(path)
    first["kinematic"]["k_a"] = 99.0  # the caller's own copy
    assert load_yaml(path) == {"kinematic": {"k_a": 1.0}}
    path.write_text("kinematic:\n  k_a: 2.0\n")
    assert load_yaml(path) == {"kinematic": {"k_a": 2.0}}
