"""Helper variants' parts: the teleop client's Jacobian IK law among a policy's inputs (`IKHint`) or
in its action path (a residual policy). The core network (`rl/policy.py`) knows none of them: it
sees what `rl/policy_inputs.py` composes. Kept for the experiments that measured them, always
labelled `helper`, never a headline (`rl/variants.py`)."""
