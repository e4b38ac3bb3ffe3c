"""The coordinates of a tool pose, per kinematic structure: the IK unit's inputs, its
registers, the float references and the scenario files all name them from here."""

from types import MappingProxyType


__all__ = ["POSE_NAMES"]

#: Names of the pose coordinates of each kinematic structure: the tool point, then the tool
#: angles.
POSE_NAMES = MappingProxyType({"rvm1": ("x", "y", "z", "pitch", "roll"),
                               "scara": ("x", "y", "z", "yaw")})
