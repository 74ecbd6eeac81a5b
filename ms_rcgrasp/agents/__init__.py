"""Robot agents registered with ManiSkill on import."""

from .rcgrasp_arm import RCGraspArm

__all__ = ["RCGraspArm"]
