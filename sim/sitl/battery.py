"""The SITL vehicle's battery: a BlueROV2 pack whose voltage sags with the thrusters' current.

A deliberately simple model, enough for SYS_STATUS and BATTERY_STATUS to move the way a real
pack's do (what a ground station's and MAVSDK's battery displays and warnings read):

- Pack: Blue Robotics' 14.8 V (4S) 18 Ah lithium-ion battery, 16.8 V full, ~12.8 V empty.
- Open-circuit voltage: linear in the state of charge between those two (a real curve is flatter
  in the middle; the simplification is honest and documented).
- Current: the electronics' base draw plus, for each thruster, ``I_max ((|pwm - 1500| - dead
  band) / (400 - dead band))^2``: a T200 draws about 24 A at full throttle on 16 V and about a
  quarter of that at half stick (Blue Robotics' T200 performance data), nothing in its dead band.
- Terminal voltage: ``OCV - I R`` with the pack's internal resistance (sag under load).
- Consumed charge and energy integrate the current over simulated time.

ArduPilot reports the pack through AP_BattMonitor (libraries/AP_BattMonitor/AP_BattMonitor.cpp,
``GCS_MAVLINK::send_battery_status`` in libraries/GCS_MAVLink/GCS_Common.cpp): SYS_STATUS
carries voltage (mV), current (cA) and the remaining percentage, computed from the consumed mAh
against ``BATT_CAPACITY``; BATTERY_STATUS repeats them with the consumed mAh and energy (hJ).
The model does not feed back into the thrust (the plant's thrust curve stays at its voltage).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

BLUEROV2_CAPACITY_MAH = 18000.0   # Blue Robotics 14.8 V 18 Ah Li-ion
BLUEROV2_FULL_V = 16.8            # 4 cells x 4.2 V
BLUEROV2_EMPTY_V = 12.8           # 4 cells x 3.2 V, the bottom of the useful range
BLUEROV2_NOMINAL_V = 14.8
INTERNAL_RESISTANCE_OHM = 0.025   # pack + tether-less wiring, order of magnitude
BASE_CURRENT_A = 1.0              # autopilot, companion, camera, lights off
T200_MAX_CURRENT_A = 24.0         # T200 at full throttle, 16 V (Blue Robotics performance data)
T200_DEADBAND_US = 28.0           # 1472..1528 us: no thrust, no current
PWM_NEUTRAL_US = 1500.0
PWM_RANGE_US = 400.0


@dataclass
class Battery:
    """State of one pack; ``step(pwm, dt)`` draws the current for ``dt`` s of simulated time."""

    capacity_mah: float = BLUEROV2_CAPACITY_MAH
    full_v: float = BLUEROV2_FULL_V
    empty_v: float = BLUEROV2_EMPTY_V
    resistance_ohm: float = INTERNAL_RESISTANCE_OHM
    base_current_a: float = BASE_CURRENT_A
    consumed_mah: float = 0.0
    consumed_wh: float = 0.0
    current_a: float = BASE_CURRENT_A

    def thruster_current(self, pwm: Sequence[float]) -> float:
        """The thrusters' total current (A) at the given servo outputs (us)."""
        total = 0.0
        span = PWM_RANGE_US - T200_DEADBAND_US
        for p in pwm:
            if not math.isfinite(float(p)):
                continue
            excess = abs(float(p) - PWM_NEUTRAL_US) - T200_DEADBAND_US
            if excess > 0.0:
                total += T200_MAX_CURRENT_A * min(excess / span, 1.0) ** 2
        return total

    @property
    def state_of_charge(self) -> float:
        """Remaining fraction of the capacity, 0..1."""
        return min(max(1.0 - self.consumed_mah / self.capacity_mah, 0.0), 1.0)

    @property
    def open_circuit_voltage(self) -> float:
        return self.empty_v + (self.full_v - self.empty_v) * self.state_of_charge

    @property
    def voltage(self) -> float:
        """Terminal voltage (V): open-circuit voltage minus the sag of the present current."""
        return max(self.open_circuit_voltage - self.current_a * self.resistance_ohm, 0.0)

    def remaining_percent(self, capacity_mah: float | None = None) -> int:
        """ArduPilot's battery_remaining: 100 (1 - consumed / BATT_CAPACITY), clamped, or -1 when
        the capacity is not set (AP_BattMonitor_Backend::capacity_remaining_pct)."""
        capacity = self.capacity_mah if capacity_mah is None else capacity_mah
        if not capacity > 0.0:
            return -1
        return round(min(max(100.0 * (1.0 - self.consumed_mah / capacity), 0.0), 100.0))

    def step(self, pwm: Sequence[float], dt: float, armed: bool) -> None:
        """Draw the current of ``pwm`` (the thrusters draw only when armed) for ``dt`` s."""
        self.current_a = self.base_current_a + (self.thruster_current(pwm) if armed else 0.0)
        if dt > 0.0:
            self.consumed_mah += self.current_a * dt / 3.6      # A s -> mAh
            self.consumed_wh += self.voltage * self.current_a * dt / 3600.0


__all__ = ["BLUEROV2_CAPACITY_MAH", "BLUEROV2_NOMINAL_V", "Battery"]
