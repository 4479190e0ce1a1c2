"""Bad values get a clear error at the boundary, never a crash later or a silent default."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.allocation import load_allocator
from autopilot.cli import main
from autopilot.config import ConfigError
from autopilot.core.mission import Mission
from autopilot.core.output import ManualControlOutput
from autopilot.guidance import paper_circle
from autopilot.service.config import load_service_config
from autopilot.service.vehicle_clock import VehicleClock
from sim.noise import NoiseModel
from sim.sitl.vehicle import SitlConfig


def test_mission_refuses_a_non_finite_engage_time() -> None:
    with pytest.raises(ValueError):
        Mission(paper_circle()).engage(np.zeros(3), math.nan)


def test_vehicle_clock_ignores_nan_stamps() -> None:
    clock = VehicleClock()
    assert clock.add(0.0, 1.0)
    assert not clock.add(0.01, math.nan)
    assert clock.latest.vehicle == 1.0


@pytest.mark.parametrize("gain", [0.0, -0.5, 1.5, math.nan, math.inf])
def test_manual_control_stage_refuses_a_bad_pilot_gain(gain: float) -> None:
    with pytest.raises(ValueError, match="pilot_gain"):
        ManualControlOutput(load_allocator("bluerov2"), 1, pilot_gain=gain)


def test_fractional_passthrough_channel_names_the_key() -> None:
    with pytest.raises(ConfigError) as err:
        load_service_config(overrides={"output.passthrough_channels": [9.5, 10, 11, 12, 13, 14]})
    assert err.value.key == "output.passthrough_channels"


def test_run_refuses_both_vehicle_address_and_listen(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["run", "--vehicle-address", "127.0.0.1:14550", "--listen", "127.0.0.1:14551"])
    assert exc.value.code == 2
    assert "not allowed with" in capsys.readouterr().err


def test_noise_model_checks_each_group_of_variances() -> None:
    with pytest.raises(ValueError):
        NoiseModel(process_position_var=(1e-5, 1e-5), process_velocity_var=(1e-3, 1e-3, 1e-4, 1e-4))


@pytest.mark.parametrize("field,value", [("max_rate_hz", 0.0), ("max_rate_hz", -1.0),
                                         ("pilot_gain", 0.0), ("pilot_gain", math.nan)])
def test_sitl_config_refuses_bad_rates_and_gains(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        SitlConfig(**{field: value})


def test_a_key_given_twice_in_a_config_file_is_an_error(tmp_path) -> None:
    from autopilot.config import ConfigError, load_yaml

    path = tmp_path / "service.yaml"
    path.write_text("control:\n  rate: 100\n  rate: 50\n")
    with pytest.raises(ConfigError, match="duplicate key 'rate'"):
        load_yaml(path)


@pytest.mark.parametrize("schema", ["true", "1.0", "\"1\"", "2"])
def test_a_command_of_another_schema_type_is_refused(schema: str) -> None:
    from autopilot.telemetry.schema import SchemaError, decode_command

    with pytest.raises(SchemaError, match="schema"):
        decode_command(f'{{"schema": {schema}, "command": "pause"}}'.encode())
    assert decode_command(b'{"schema": 1, "command": "pause"}') == "pause"


@pytest.mark.parametrize("value", ["nan", "-5", "0", "inf"])
def test_bad_durations_are_refused_before_anything_runs(value: str) -> None:
    from autopilot.cli import main

    assert main(["run", "--duration", value, "--no-telemetry"]) == 2
    assert main(["demo", "--duration", value]) == 2
