"""Policy variants: what a task's network sees and whether a hand-written controller acts beside it.

One named choice per run (`TrainConfig.policy_variant`), recorded in its `config.json`, its report
and every results row, so that a result can never silently mean "with the IK law". A *learned*
variant's action is the network's output alone and its inputs are the env's 63-dim pose state,
optionally with geometry computed from those 63 numbers (`grasp_features.py`). A *helper* variant
puts the teleop client's Jacobian IK law among the inputs (`helpers/ik_hint.py`) or adds the network's
output to it (a residual policy): useful, kept, always labelled, never a headline
(`docs/learning.md`, *Policy variants*).
"""

from __future__ import annotations

from dataclasses import dataclass

IK_HINT_GOALS = {1: "pregrasp", 2: "grasp", 3: "grasp"}
"""the pose each task's IK hint steers toward"""


@dataclass(frozen=True)
class PolicyVariant:
    name: str
    grasp_feature_tasks: tuple[int, ...]
    """tasks whose policies see the 15 grasp-relative inputs (a single policy counts as Task 1)"""
    ik_hint_tasks: tuple[int, ...]
    """tasks whose policies see the IK hint: the controller's joint velocities toward their goal"""
    hint_residual_tasks: tuple[int, ...]
    """tasks whose policies add their output to the IK hint (each also in `ik_hint_tasks`)"""
    description: str
    rotation_6d_tasks: tuple[int, ...] = ()
    """tasks whose policies see the pose state's rotations as matrix columns (`rotations.rotation_6d`)"""

    @property
    def learned(self) -> bool:
        """No controller among the inputs nor in the action path: the network acts alone."""
        return not self.ik_hint_tasks and not self.hint_residual_tasks


POLICY_VARIANTS = {v.name: v for v in (
    PolicyVariant("pose63", (), (), (), "learned: the paper's 63-dim pose state only"),
    PolicyVariant("pose63+rel", (1, 2, 3), (), (),
                  "learned: the pose state plus 15 grasp-relative numbers computed from it"),
    PolicyVariant("pose63+rel+rot6d", (1, 2, 3), (), (),
                  "learned: pose63+rel with the state's quaternions as rotation-matrix columns (continuous)",
                  rotation_6d_tasks=(1, 2, 3)),
    PolicyVariant("hint", (1,), (1,), (),
                  "helper: Task 1 also sees the IK law's joint velocities toward its goal (the IK hint)"),
    PolicyVariant("residual", (1,), (1, 2), (1, 2),
                  "helper: Tasks 1-2 act as residuals on the IK law (network output + IK hint)"),
)}
LEARNED_VARIANTS = tuple(name for name, v in POLICY_VARIANTS.items() if v.learned)


def policy_variant(name: str) -> PolicyVariant:
    try:
        return POLICY_VARIANTS[name]
    except KeyError:
        raise ValueError(f"unknown policy variant {name!r}; variants: {sorted(POLICY_VARIANTS)}") from None


def variant_label(name: str) -> str:
    """How results name a variant: `pose63+rel (learned)`, `residual (helper: ...)`."""
    variant = policy_variant(name)
    return f"{name} ({variant.description})"
