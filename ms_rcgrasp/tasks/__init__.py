"""The RCGrasp tasks, registered with ManiSkill on import."""

from .grasp_env import RCGraspTaskEnv
from .task_envs import ApproachGraspPointEnv, CloseHandEnv, FaceGraspDirectionEnv, GraspEnv

TASK_ENV_IDS = {
    1: "RCGrasp-FaceGraspDirection-v1",
    2: "RCGrasp-ApproachGraspPoint-v1",
    3: "RCGrasp-CloseHand-v1",
}
CHAINED_ENV_ID = "RCGrasp-Grasp-v1"

__all__ = ["RCGraspTaskEnv", "FaceGraspDirectionEnv", "ApproachGraspPointEnv", "CloseHandEnv", "GraspEnv",
           "TASK_ENV_IDS", "CHAINED_ENV_ID"]
