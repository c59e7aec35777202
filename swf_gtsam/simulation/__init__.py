"""The paper's simulator: circle scenario and unicycle / differential-drive odometry."""

from swf_gtsam.geometry import apply_odometry
from swf_gtsam.simulation.motion import (
    unicycle_increment,
    unicycle_increment_jacobian,
    unicycle_odometry,
    wheel_noise_to_unicycle_covariance,
    wheel_odometry,
    wheel_speeds_to_unicycle,
)
from swf_gtsam.simulation.scenario import SimulationConfig, simulate

__all__ = [
    "SimulationConfig",
    "simulate",
    "apply_odometry",
    "unicycle_increment",
    "unicycle_increment_jacobian",
    "unicycle_odometry",
    "wheel_noise_to_unicycle_covariance",
    "wheel_odometry",
    "wheel_speeds_to_unicycle",
]
