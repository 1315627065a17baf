"""Vehicle models of the VBI simulator (see :mod:`simulator.vehicles.base` for the interface)."""

from simulator.vehicles.base import GRAVITY_M_S2, Vehicle, VehicleResponse, moving_force_vehicle

__all__ = ["GRAVITY_M_S2", "Vehicle", "VehicleResponse", "moving_force_vehicle"]
