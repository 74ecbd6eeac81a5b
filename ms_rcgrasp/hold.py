"""The hold test: would the grasp carry the cup? A scripted lift right after a successful episode.

The paper's (and the envs') success is a closed hand on the handle. A user also wants to know the
grasp would lift the cup, so the evaluation follows every success with this test: the hand stays
closed and the TCP rises `lift` m over `steps` control steps, steered by the teleop client's
Jacobian IK toward a target moving straight up. Held = the cup rose at least `min_rise` and stayed
within `max_slip` of where it sat in the hand at every step (`tasks.hold_check`, the criterion an
env built with `hold_test=` also makes Task 3's success). Each result also says where the hand closed
(`grasp_placement`): a dropped cup is read against it.
"""

from __future__ import annotations

import numpy as np
import torch

from .objects.cup import grasp_frame_world
from .scripted import IKExpert
from .tasks.geometry import roll_error
from .tasks.hold_check import HoldTest, lift

__all__ = ["HoldTest", "lift_and_check", "grasp_placement", "close_expert_grasp", "grasp_window", "PLACEMENT"]


def lift_and_check(env, test: HoldTest = HoldTest()) -> dict:
    """Run the lift on `env` (a single RCGrasp env in the state a grasp left it) and judge it
    (`tasks.hold_check.lift`); the result also says where the hand closed (`grasp_placement`)."""
    base = env.unwrapped
    placement = grasp_placement(base)
    return dict(**lift(base, test), **placement)


PLACEMENT = ("depth_mm", "closing_mm", "normal_mm", "roll_deg")
"""`grasp_placement`'s keys"""


def grasp_placement(base) -> dict[str, float]:
    """Where the TCP sits against the grasp frame, in the frame's axes: `depth_mm` along the
    approach (negative: short of the point), `closing_mm` along the closing axis, `normal_mm`
    along the third axis, and `roll_deg`, the closing axis's misalignment (the env's `roll_error`)."""
    point, approach, closing = (v[0].double() for v in grasp_frame_world(base.cup.pose, base.cup_spec))
    offset = base.agent.tcp_pose.p[0].double() - point
    hand_y = base.hand_axes()[0][0].double()
    return dict(depth_mm=1000 * float(offset @ approach), closing_mm=1000 * float(offset @ closing),
                normal_mm=1000 * float(offset @ torch.linalg.cross(approach, closing)),
                roll_deg=float(torch.rad2deg(roll_error(hand_y[None], closing[None]))[0]))


def close_expert_grasp(env, seed: int, offset: tuple[float, float, float] = (0.0, 0.0, 0.0), steps: int = 40) -> dict:
    """The IK expert's Task 3 on a `RCGrasp-CloseHand-v1` env from seed `seed`, with its goal moved
    by `offset` (m, in the grasp frame: x along the closing axis's normal, y the closing axis, z the
    approach); returns the last step's info. A zero offset is a good grasp; 1 cm along y puts one
    finger off the handle (the hold test's negative case)."""
    base = env.unwrapped
    expert = IKExpert(base)
    env.reset(seed=seed)
    goal = expert.goal(3)
    goal[:3, 3] += goal[:3, :3] @ np.asarray(offset, dtype=np.float64)
    info = {}
    for _ in range(steps):
        _, _, _, _, info = base.step(torch.as_tensor(expert.action_to(goal, gripper=-1.0))[None])
    return info


def grasp_window(held: dict[float, list[bool]]) -> float:
    """The largest offset m (of those measured, mm) such that every grasp at every offset within
    +-m of the exact point held: how precisely a shape must be grasped along one axis. 0 when the
    exact grasp itself dropped, or when no offset beside it held on every try."""
    if not all(held.get(0.0, [False])):
        return 0.0
    window = 0.0
    for m in sorted({abs(o) for o in held if o != 0.0}):
        if not all(all(held.get(o, [False])) for o in (-m, m)):
            break
        window = m
    return window
