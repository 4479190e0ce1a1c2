"""Vehicle models loaded from ``config/vehicles``."""

from autopilot.vehicle.model import (
    VehicleModel,
    available_vehicles,
    body_to_ned,
    load_vehicle,
    ned_to_body,
    rotation,
    wrap_angle,
    wrap_angle_float,
)

__all__ = [
    "VehicleModel",
    "available_vehicles",
    "body_to_ned",
    "load_vehicle",
    "ned_to_body",
    "rotation",
    "wrap_angle",
    "wrap_angle_float",
]
