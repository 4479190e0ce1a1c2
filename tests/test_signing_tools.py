"""Signing made easy: ``keygen``, ``setup-signing`` (against the SITL vehicle), and a service that
says so while it flies unsigned."""

from __future__ import annotations

import re
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT, service_config, wait_until
from pymavlink.dialects.v20 import ardupilotmega as m

from autopilot.config import config_file
from autopilot.link.signing_tools import read_key_file, write_key_to_config, yaml_snippet
from autopilot.service.commands import UNSIGNED_TEXT, SecurityNotices
from autopilot.service.config import load_service_config


def _cli(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "autopilot", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def test_keygen_prints_64_hex_digits_and_writes_mode_0600(tmp_path: Path) -> None:
    out = _cli("keygen")
    assert out.returncode == 0
    assert re.fullmatch(r"[0-9a-f]{64}\n", out.stdout)
    assert _cli("keygen").stdout != out.stdout
    path = tmp_path / "signing.key"
    assert _cli("keygen", "--out", str(path)).returncode == 0
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    text = path.read_text()
    assert re.fullmatch(r"[0-9a-f]{64}\n", text)
    assert text.strip() not in _cli("keygen", "--out", str(path)).stderr
    assert path.read_text() == text, "an existing key file was overwritten without --force"
    assert _cli("keygen", "--out", str(path), "--force").returncode == 0
    assert path.read_text() != text and stat.S_IMODE(path.stat().st_mode) == 0o600
    assert len(read_key_file(path)) == 32


def test_key_goes_into_service_yaml_keeping_comments(tmp_path: Path) -> None:
    target = tmp_path / "service.yaml"
    shutil.copy(config_file("service.yaml"), target)
    before = target.read_text()
    key = bytes(range(32))
    write_key_to_config(target, key)
    after = target.read_text()
    assert stat.S_IMODE(target.stat().st_mode) == 0o600
    assert after.count("\n") == before.count("\n") or after.count("\n") == before.count("\n") + 1
    assert "# The companion service" in after and "# MAV_COMP_ID_ONBOARD_COMPUTER" in after
    cfg = load_service_config(target, {"recording.directory": ""})
    assert cfg.link.signing_key == key
    # again, over a block-form entry: replaced, not duplicated
    text = after.replace(f"  signing: {{key_hex: \"{key.hex()}\"}}\n",
                         f"  signing:\n    key_hex: {key.hex()}\n    link_id: 3\n")
    target.write_text(text)
    write_key_to_config(target, bytes(32 * [7]))
    assert load_service_config(target, {"recording.directory": ""}).link.signing_key == bytes(32 * [7])
    assert target.read_text().count("signing:") == 1
    assert f"key_hex: \"{key.hex()}\"" in yaml_snippet(key)


def test_security_notices_once() -> None:
    sent: list[tuple[str, int]] = []
    notices = SecurityNotices(service_config(), lambda text, sev: sent.append((text, sev)))
    notices.tick(False)
    notices.tick(True)
    notices.tick(True)
    assert sent == [(UNSIGNED_TEXT, m.MAV_SEVERITY_WARNING)]
    assert notices.counters() == {"unsigned_link": 1}
    signed = service_config({"mavlink.signing": {"key_hex": "ab" * 32}})
    assert SecurityNotices(signed, lambda *_: None).counters() == {"unsigned_link": 0}


@pytest.mark.integration
@pytest.mark.timeout(120)
def test_setup_signing_on_the_sitl_then_it_refuses_unsigned(tmp_path: Path, sitl_process, udp_clients,
                                                            run_service) -> None:
    sitl = sitl_process()
    key_file = tmp_path / "signing.key"
    assert _cli("keygen", "--out", str(key_file)).returncode == 0
    key = read_key_file(key_file)
    # Before: the vehicle obeys an unsigned GCS.
    plain = udp_clients(sitl.port)
    assert plain.command(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == \
        m.MAV_RESULT_ACCEPTED
    service_yaml = tmp_path / "service.yaml"
    shutil.copy(config_file("service.yaml"), service_yaml)
    out = _cli("setup-signing", "--key-file", str(key_file), "--url", f"udpout:127.0.0.1:{sitl.port}",
               "--config", str(service_yaml), "--timeout", "10")
    assert out.returncode == 0, out.stderr
    assert key.hex() not in out.stdout + out.stderr, "the key was printed"
    # After: unsigned packets are refused (no answer), signed ones obeyed.
    with pytest.raises(AssertionError):
        plain.wait_for(lambda x: x.get_type() == "COMMAND_ACK", timeout=1.5,
                       every=lambda: plain.mav.command_long_send(1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0,
                                                                 m.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                                                 0, 0, 0, 0, 0, 0))
    signed = udp_clients(sitl.port, key=key)
    ack = signed.command(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == m.MAV_RESULT_ACCEPTED
    # The service, from the config setup-signing wrote, flies signed and says so in its status.
    config = load_service_config(service_yaml, {"recording.directory": "",
                                                "mavlink.url": f"udpout:127.0.0.1:{sitl.port}",
                                                "telemetry.enabled": False})
    assert config.link.signing_key == key
    running = run_service(config, duration=30.0)
    service = running.service
    wait_until(lambda: service.engaged, 30.0, "the signed service engaged")
    counters = service.status(0.0).counters
    assert counters["unsigned_link"] == 0
    assert counters["bad_signature"] == 0
    assert counters["packets"] > 0


@pytest.mark.integration
@pytest.mark.timeout(60)
def test_sitl_takes_the_key_on_the_command_line(sitl_process, udp_clients) -> None:
    key = bytes(range(32))
    sitl = sitl_process("--signing-key", key.hex())
    assert udp_clients(sitl.port, key=key).command(
        m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == m.MAV_RESULT_ACCEPTED
    plain = udp_clients(sitl.port)
    with pytest.raises(AssertionError):
        plain.wait_for(lambda x: x.get_type() == "COMMAND_ACK", timeout=1.0,
                       every=lambda: plain.mav.command_long_send(1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0,
                                                                 m.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                                                 0, 0, 0, 0, 0, 0))
