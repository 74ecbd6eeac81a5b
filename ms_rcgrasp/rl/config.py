"""Everything a training run is configured by, as dataclasses with the defaults we use.

One `TrainConfig` drives the synchronous trainer, the learner and every rollout worker; it travels
as JSON (the learner answers workers' config queries with it), and `from_dict` rejects unknown or
mistyped keys so a typo in a preset is an error rather than a silently ignored setting.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from .. import bounded_json
from ..config_dicts import strict_from_dict
from .corrective_demos import CorrectiveConfig
from .policy import PolicyConfig
from .variants import IK_HINT_GOALS, policy_variant


MAX_CONFIG_BYTES = 64 * 1024 * 1024
"""a training config inlines initial-state pools and demo frames; far larger is not one of ours"""


@dataclass
class ReverseCurriculumConfig:
    tasks: tuple[int, ...] = ()
    """tasks whose per-task stages start episodes along their demo segments (empty: off)"""
    step_back: int = 8
    """frames a frontier moves back once the policy succeeds from it"""
    window: int = 4
    """episodes started exactly at a frontier that decide whether it moves"""
    threshold: float = 0.75
    """share of those episodes that must succeed"""
    decay: float = 0.5
    """a start `k` frames behind the frontier has weight decay**k: most starts are at or near it"""
    ordinary_share: float = 0.25
    """share of resets from the env's own start distribution while demos remain unsolved"""
    qpos_noise: float = 0.01
    """std (rad) of the noise on a demo state's arm joints: recoveries, not one replayed state"""
    time_limit_base: int = 20
    time_limit_ratio: float = 1.5
    """a curriculum episode is truncated after base + ratio x (the demo's frames left) steps"""

    def __post_init__(self):
        if not set(self.tasks) <= {1, 2, 3}:
            raise ValueError(f"curriculum.tasks must name tasks 1-3, got {list(self.tasks)}")
        if self.step_back < 1 or self.window < 1 or not 0 < self.threshold <= 1 or not 0 < self.decay <= 1:
            raise ValueError(f"curriculum: need step_back >= 1, window >= 1, 0 < threshold <= 1, 0 < decay <= 1, got "
                             f"{self.step_back}, {self.window}, {self.threshold}, {self.decay}")
        if not 0 <= self.ordinary_share < 1:
            raise ValueError(f"curriculum.ordinary_share must be in [0, 1), got {self.ordinary_share}")


@dataclass
class StartReplayConfig:
    """Failed starts replayed (prioritized level replay, Jiang et al. 2021, in its simplest form):
    each worker keeps the start states (arm and cup) of its episodes that failed, and starts a share
    of its episodes there again, so the placements the policy fails on are trained on more often
    than the env's start distribution draws them."""

    tasks: tuple[int, ...] = ()
    """one-task envs whose episodes replay failed starts (empty: off); never the chained env"""
    share: float = 0.25
    """share of resets that replay a failed start while one is kept"""
    capacity: int = 32
    """failed starts a worker keeps, the oldest dropped first; a replayed start that fails again
    is kept again, one that succeeds is dropped"""

    def __post_init__(self):
        if not set(self.tasks) <= {1, 2, 3}:
            raise ValueError(f"start_replay.tasks must name tasks 1-3, got {list(self.tasks)}")
        if not 0 < self.share < 1 or self.capacity < 1:
            raise ValueError(f"start_replay: need 0 < share < 1 and capacity >= 1, got {self.share}, {self.capacity}")


@dataclass
class EnvConfig:
    env_id: str = "RCGrasp-FaceGraspDirection-v1"
    obs_mode: str = "state"
    control_mode: str = "pd_joint_vel"
    reward_mode: str = "dense"
    kwargs: dict = field(default_factory=dict)
    """extra `gym.make` keyword arguments (ManiSkill env kwargs such as `step_limit`)"""


@dataclass
class PPOConfig:
    lr: float = 3e-4
    lr_schedule: str = "linear"
    """'linear' (to 0 over `total_env_steps`) or 'constant'"""
    gamma: float = 0.99
    gae_lambda: float = 0.95
    epochs: int = 4
    minibatches: int = 4
    """per epoch; chunks (one env's consecutive steps each) are split between minibatches whole"""
    clip: float = 0.2
    value_coef: float = 0.5
    entropy_coef: float = 0.0
    max_grad_norm: float = 0.5
    target_kl: float | None = 0.02
    """stop an update's epochs once a minibatch's approximate KL(old || new) exceeds 1.5x this
    (as SB3 and CleanRL do; None: never): a cloned policy's small std makes each step large"""
    critic_warmup_updates: int = 0
    """after a BC warm start, this many updates train only the value head (0: off): a fresh
    critic's advantages are noise that drags the cloned policy away"""
    normalize_values: bool = True
    """the value head predicts returns standardised by running statistics (`value_norm`): it
    shares the LSTM with the action head, and raw targets far from zero would own the gradient"""


@dataclass
class GAILConfig:
    lr: float = 1e-3
    hidden: int = 256
    updates_per_batch: int = 20
    minibatch: int = 256
    """policy and demo samples per discriminator step (drawn with replacement)"""
    gradient_penalty: float = 1.0
    """zero-centred penalty on the gradient at interpolated (state, action) pairs: keeps the
    discriminator smooth, so its reward has a slope where it separates demos and policy well"""
    reward_clip: float = 10.0
    normalize_reward: bool = False
    """divide the GAIL reward by its running std (floored at 0.1; no mean shift, which would
    change the survival bias); off by default, as -log(1 - D) has a natural scale"""
    absorbing_steps: float | None = None
    """terminal steps bootstrap from their absorbing state's reward for this many steps; None: the
    absorbing state's real horizon 1 / (1 - gamma), as in DAC (a shorter cap pays hovering more
    than finishing)"""
    obs_min_std: float = 0.01
    """floor of the discriminator's input normaliser's std, as the policy's: inputs the demos hold
    nearly constant (the resting cup's height and tilt) must not separate policy from demos alone"""


@dataclass
class BCConfig:
    steps: int = 0
    """gradient steps of the behaviour-cloning warm start from the task's demo segments (0: off)"""
    tasks: tuple[int, ...] = (1, 2, 3)
    """the tasks whose policies are warm-started (a single policy always is)"""
    steps_per_task: dict[str, int] = field(default_factory=dict)
    """gradient steps for one task (key "1"-"3") instead of `steps`: the warm start is a large
    fixed cost on CPU, and a task with short, simple segments (Task 3's) is fitted in fewer"""
    lr: float = 1e-3
    sequence_steps: int = 32
    batch_sequences: int = 16
    fit_log_std: bool = True
    """after BC, set the policy's std per action to the RMS residual of the demos' actions about
    the fitted mean (the Gaussian's maximum-likelihood std), within `std_range`: exploration then
    matches the demos' own spread"""
    std_range: tuple[float, float] = (0.05, 0.5)
    freeze_obs_norm: bool = True
    """keep the observation normaliser BC fitted to the demos fixed afterwards: the cloned policy's
    input scaling is part of what it learned"""
    demo_loss_weight: float = 0.0
    """weight of the BC loss on the task's demos added to every PPO minibatch after the warm start,
    decayed by `demo_loss_decay` per update (DAPG's demo term; 0: off); the step-penalty stage ends it"""
    demo_loss_decay: float = 0.97
    torch_threads: int = 0
    """torch threads of the warm start (0: every core): nothing else runs meanwhile, the workers
    wait for its weights"""
    corrective: CorrectiveConfig = field(default_factory=CorrectiveConfig)
    """corrective copies of the cloned tasks' demo segments (`corrective_demos.py`): the arm moved
    off the operator's path, labelled with the teleop IK toward the operator's recorded target"""

    def __post_init__(self):
        if not set(self.tasks) <= {1, 2, 3}:
            raise ValueError(f"bc.tasks must name tasks 1-3, got {list(self.tasks)}")
        if not set(self.steps_per_task) <= {"1", "2", "3"} or any(
                isinstance(n, bool) or not isinstance(n, int) or n < 0 for n in self.steps_per_task.values()):
            raise ValueError(f"bc.steps_per_task maps tasks \"1\"-\"3\" to steps >= 0, got {self.steps_per_task}")

    def steps_for(self, task: int) -> int:
        """The warm start's gradient steps for `task`."""
        return self.steps_per_task.get(str(task), self.steps)


@dataclass
class RewardMix:
    """How a task's learning reward is made: the paper's stage weights."""

    env: float = 1.0
    gail: float = 0.0
    next_task: float = 0.0
    """weight of U(i+1), credited to task i's last step once task i+1 completes (whole-motion stage)"""
    env_scale: float = 0.1
    """env rewards are multiplied by this before mixing (Task 3's success bonus is 100)"""


SCENE_KWARGS = ("cup", "target_frame")


@dataclass
class TrainConfig:
    env: EnvConfig = field(default_factory=EnvConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    gail: GAILConfig = field(default_factory=GAILConfig)
    bc: BCConfig = field(default_factory=BCConfig)
    mix: RewardMix = field(default_factory=RewardMix)
    demos: str | None = None
    """folder of a demo set (`rcgrasp demos record`); needed when `mix.gail` > 0 or `bc.steps` > 0"""
    demo_speedup: dict[str, int] = field(default_factory=dict)
    """per task ("1", "2", "3"), a whole factor its demo segments are sped up by for BC and GAIL
    (`TaskSegments.sped_up`; absent: 1, the operator's pace)"""
    curriculum: ReverseCurriculumConfig = field(default_factory=ReverseCurriculumConfig)
    start_replay: StartReplayConfig = field(default_factory=StartReplayConfig)
    demo_starts: dict[str, dict] = field(default_factory=dict)
    """per task ("1", "2", ...), the demo frames its reverse curriculum starts from
    (`DemoStarts.to_dict`), inlined from `demos` by `with_demo_starts` so that workers on other
    machines need no demo files"""
    chunk_steps: int = 64
    batch_chunks: int = 16
    """chunks per PPO update of one task's policy"""
    total_env_steps: int = 100_000
    max_policy_lag: int = 2
    """chunks acted by a policy more than this many versions old are dropped by the learner"""
    max_sender_share: float = 0.5
    """the most of one batch a single sender (with TLS: a worker certificate) may fill while other
    senders' chunks are queued; the rest of its chunks wait (and go stale if it floods)"""
    policy_variant: str = "pose63+rel"
    """what every task's network sees and whether a controller acts beside it (`variants.py`):
    `pose63`, `pose63+rel` learned; `hint`, `residual` helpers with the teleop IK law"""
    single_policy: bool = False
    """one policy for the whole motion of a chained env (the paper's gail-only and rl-only
    baselines): task switches do not end its episodes and its demos are whole episodes"""
    seed: int = 0
    torch_threads: int = 1
    device: str = "cpu"

    def __post_init__(self):
        if self.chunk_steps < 2 or self.batch_chunks < 1 or self.ppo.minibatches > self.batch_chunks:
            raise ValueError(f"need chunk_steps >= 2 and 1 <= ppo.minibatches <= batch_chunks, got chunk_steps="
                             f"{self.chunk_steps}, batch_chunks={self.batch_chunks}, minibatches={self.ppo.minibatches}")
        variant = policy_variant(self.policy_variant)  # an unknown name is an error here, not in a worker
        cup = self.env.kwargs.get("cup", "default")
        if cup != "default" and self.target_frame == "cup" and (variant.grasp_feature_tasks or variant.ik_hint_tasks):
            raise ValueError(f"policy variant {self.policy_variant!r} composes the state's cup frame with the default "
                             f"cup's grasp, so it cannot train on cup={cup!r}: set env.kwargs.target_frame 'grasp' "
                             f"(the state then carries each shape's grasp frame)")
        if not (set(self.demo_speedup) <= {"1", "2", "3"} and all(isinstance(f, int) and f >= 1 for f in self.demo_speedup.values())):
            raise ValueError(f"demo_speedup maps tasks '1'-'3' to whole factors >= 1, got {self.demo_speedup}")
        if not 0 < self.max_sender_share <= 1:
            raise ValueError(f"max_sender_share must be in (0, 1], got {self.max_sender_share}")
        if self.ppo.lr_schedule not in ("linear", "constant"):
            raise ValueError(f"ppo.lr_schedule must be 'linear' or 'constant', got {self.ppo.lr_schedule!r}")

    def with_demo_starts(self, tasks: tuple[int, ...]) -> "TrainConfig":
        """This config with the demo frames of `tasks`' curricula inlined (those in
        `curriculum.tasks`), read from the demo set `demos`."""
        wanted = [t for t in tasks if t in self.curriculum.tasks]
        if not wanted:
            return self
        if not self.demos:
            raise ValueError(f"curriculum.tasks {list(self.curriculum.tasks)} start episodes at demo frames: set `demos`")
        from ..demos.dataset import DemoSet

        demos = DemoSet(self.demos)
        return replace(self, demo_starts={**self.demo_starts,
                                          **{str(t): demos.start_states(t - 1).to_dict() for t in wanted}})

    @property
    def target_frame(self) -> str:
        """what the training env's pose state holds in its target slot (`target_frame`: cup or grasp)"""
        return self.env.kwargs.get("target_frame", "cup")

    @property
    def scene_kwargs(self) -> dict:
        """the training env's kwargs that say what is grasped and how the state shows it: every env
        that rolls out this run's policies (pools, evaluations) must take them"""
        return {k: self.env.kwargs[k] for k in SCENE_KWARGS if k in self.env.kwargs}

    @property
    def absorbing_horizon(self) -> float:
        """How many steps of its reward a GAIL absorbing state is worth (`GAILConfig.absorbing_steps`)."""
        steps = self.gail.absorbing_steps
        return 1.0 / (1.0 - self.ppo.gamma) if steps is None else steps

    def policy_for(self, task: int) -> PolicyConfig:
        """The network of `task`'s policy: `policy` with the derived inputs its variant gives it.
        A single policy (the baselines) counts as Task 1's and is never a residual: one goal's
        hint is the wrong prior for the whole motion."""
        variant = policy_variant(self.policy_variant)
        return replace(self.policy, grasp_features=task in variant.grasp_feature_tasks,
                       rotation_6d=task in variant.rotation_6d_tasks,
                       ik_hint=IK_HINT_GOALS[task] if task in variant.ik_hint_tasks else None,
                       hint_residual=task in variant.hint_residual_tasks and not self.single_policy,
                       target_frame=self.target_frame)

    @property
    def batch_steps(self) -> int:
        return self.chunk_steps * self.batch_chunks

    def to_dict(self) -> dict:
        return asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1)

    @classmethod
    def from_dict(cls, data: dict) -> "TrainConfig":
        return strict_from_dict(cls, data, "training config")

    @classmethod
    def from_json(cls, text: str) -> "TrainConfig":
        try:
            data = bounded_json.loads(text, max_bytes=MAX_CONFIG_BYTES, what="training config")
        except bounded_json.JSONInputError as exc:
            raise ValueError(f"training config is not JSON: {exc}") from None
        if not isinstance(data, dict):
            raise ValueError("training config must be a JSON object")
        return cls.from_dict(data)

    @classmethod
    def load(cls, path: str | Path) -> "TrainConfig":
        return cls.from_json(Path(path).read_text())
