"""Reference trajectories for spiral writing (SMART acceleration, eq. 3.1)."""

from designer.trajectory.smart import SmartSegment, design_smart, smart_shape
from designer.trajectory.spiral import Trajectory, TrajectorySpec, build_trajectory

__all__ = ["SmartSegment", "design_smart", "smart_shape", "Trajectory", "TrajectorySpec", "build_trajectory"]
