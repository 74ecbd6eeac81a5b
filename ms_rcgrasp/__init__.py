"""ms_rcgrasp: ManiSkill 3 plugin for 6-DOF grasping from reward-consistent demonstrations.

Importing the package registers the `rcgrasp_arm` agent and the RCGrasp-* environments with
ManiSkill, the way importing `mani_skill.envs` registers ManiSkill's own.
"""

from . import agents, tasks  # noqa: F401  (registers the agent and the envs)

__version__ = "0.1.0"
