"""Acting: one env, one recurrent policy per task, fixed-length trajectory chunks per policy.

The same collector runs inside every rollout worker and inside the synchronous trainer, so both
produce identical `TrajectoryChunk`s. On the chained env (`RCGrasp-Grasp-v1`) the env's task
index picks the acting policy; each policy sees its own stream of steps, in which the end of its
task is an episode end (a termination by success), and its hidden state is its own. The next-task
reward U(i+1) is booked in the chunk's `next_task_rewards` at task i's last step once task i+1
completes; a full chunk waiting for that credit is held back until it is known.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
import torch

from ..messages import TRAJECTORY_STEP_FLAGS, TRAJECTORY_STEP_FLOATS, TrajectoryChunk
from ..seeds import training_seed
from .config import EnvConfig
from .policy import RecurrentPolicy
from .reverse_curriculum import Start, StartSampler
from .start_replay import FailedStartReplay, ReplayStart, replay_start

STEP_ARRAYS = TRAJECTORY_STEP_FLOATS + TRAJECTORY_STEP_FLAGS


def make_env(config: EnvConfig) -> gym.Env:
    """A single env with the standard (numpy, unbatched) gymnasium API.

    ManiSkill envs run on the CPU sim behind ManiSkill's `CPUGymWrapper`; any other registered
    gymnasium id (the tests' memory task) is made as is."""
    from mani_skill.utils.registration import REGISTERED_ENVS

    import ms_rcgrasp  # noqa: F401  (registers the RCGrasp envs in spawned processes too)

    check_env_id(config.env_id)
    if config.env_id not in REGISTERED_ENVS:
        return gym.make(config.env_id, **config.kwargs)
    from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper

    from ..tasks.task_envs import with_time_limit

    kwargs = dict(obs_mode=config.obs_mode, control_mode=config.control_mode, reward_mode=config.reward_mode,
                  render_backend="cpu", sim_backend="cpu", num_envs=1, **with_time_limit(config.kwargs))
    return CPUGymWrapper(gym.make(config.env_id, **kwargs))


def check_env_id(env_id: str) -> None:
    """Only envs registered in this process may be made from a run config: a config reaches
    workers over the network, and gymnasium imports the module of an id written `module:Env`."""
    import ms_rcgrasp  # noqa: F401  (registers the RCGrasp envs)

    if not isinstance(env_id, str) or ":" in env_id or env_id not in gym.registry:
        raise ValueError(f"env id {env_id!r} is not a registered environment (RCGrasp-*, ManiSkill's, or one "
                         "registered in this process); ids that name a module to import are refused")


def env_tasks(env: gym.Env, single_policy: bool = False) -> tuple[int, ...]:
    """The policies an env needs: one per task it runs (a foreign env is one task, numbered 1), or
    policy 1 alone in single-policy mode."""
    return (1,) if single_policy else tuple(getattr(env.unwrapped, "task_sequence", (1,)))


@dataclass
class _Stream:
    """One task policy's steps since its last published chunk."""

    task: int
    state: tuple[torch.Tensor, torch.Tensor]
    steps: dict[str, list] = field(default_factory=lambda: {name: [] for name in STEP_ARRAYS})
    h0: np.ndarray | None = None
    c0: np.ndarray | None = None
    version: int = 0
    starting: bool = True
    """the next step this policy takes begins one of its episodes (hidden state resets)"""
    held: bool = False
    episode_stats: list[dict] = field(default_factory=list)
    """the episodes whose last step is in these steps: they travel with the chunk that holds it,
    so the learner can check each against the chunk's arrays (`chunk_checks`)"""

    def __len__(self) -> int:
        return len(self.steps["obs"])


@dataclass
class CollectorTiming:
    env_s: float = 0.0
    policy_s: float = 0.0


class RolloutCollector:
    """Steps one env with per-task policies and cuts each policy's experience into chunks."""

    def __init__(self, env: gym.Env, policies: dict[int, RecurrentPolicy], chunk_steps: int, worker_id: str,
                 seed: int = 0, single_policy: bool = False, start_sampler: StartSampler | None = None,
                 start_replay: FailedStartReplay | None = None):
        """`seed` names this collector's stream of training episodes (`seeds.training_seed`);
        `start_sampler` starts episodes along demo segments (the reverse curriculum), `start_replay`
        starts a share of the others where earlier episodes failed."""
        self.env, self.policies, self.chunk_steps, self.worker_id = env, policies, chunk_steps, worker_id
        self.start_sampler = start_sampler
        self.start_replay = start_replay
        self._replayed = False
        self._start_state: ReplayStart | None = None
        self.single_policy = single_policy
        self.tasks = env_tasks(env, single_policy)
        if set(self.tasks) != set(policies):
            raise ValueError(f"env runs tasks {self.tasks} but policies were given for {sorted(policies)}")
        obs_dim, action_dim = env.observation_space.shape[-1], env.action_space.shape[-1]
        for task, policy in policies.items():
            if (policy.config.obs_dim, policy.config.action_dim) != (obs_dim, action_dim):
                raise ValueError(f"task {task} policy is for obs/action dims {policy.config.obs_dim}/"
                                 f"{policy.config.action_dim}, the env has {obs_dim}/{action_dim}")
        self.versions = {task: 0 for task in self.tasks}
        self._pending_weights: dict[int, tuple[int, dict]] = {}
        self.streams = {task: _Stream(task, policy.initial_state(1)) for task, policy in policies.items()}
        self.timing = CollectorTiming()
        self.env_steps = 0
        self._stream, self._episodes_started = seed, 0
        self._start: Start | None = None
        self._credit: dict[int, tuple[_Stream, int]] = {}
        """task k+1 -> (task k's stream, index of task k's last step) awaiting U(k+1)"""
        self._ready: list[TrajectoryChunk] = []
        self._reset()

    # ------------------------------------------------------------------ weights
    def set_weights(self, task: int, version: int, arrays: dict[str, np.ndarray]) -> None:
        """Queue new weights; they take effect at the task's next chunk start, so a chunk is acted by
        one policy version (the one it is tagged with). Checked here, when they arrive: weights that
        do not fit raise now and never reach the step loop."""
        if task not in self.policies:
            raise ValueError(f"weights for task {task}, this env runs tasks {self.tasks}")
        self.policies[task].check_arrays(arrays)
        self._pending_weights[task] = (version, arrays)
        if len(self.streams[task]) == 0:
            self._apply_weights(task)

    def _apply_weights(self, task: int) -> None:
        if task in self._pending_weights:
            version, arrays = self._pending_weights.pop(task)
            self.policies[task].load_arrays(arrays)
            self.versions[task] = version

    # ------------------------------------------------------------------ stepping
    def _reset(self) -> None:
        """Every episode gets its own seed from the training range (never an evaluation, test,
        demo or pool episode) and, with a curriculum, its start."""
        seed = training_seed(self._stream, self._episodes_started)
        self._episodes_started += 1
        self._start = self.start_sampler.sample() if self.start_sampler is not None else None
        replay = self.start_replay.sample() if self.start_replay is not None and self._start is None else None
        self._replayed = replay is not None
        self.obs, info = self.env.reset(seed=seed, options=self._start.options if self._start else replay)
        if self.start_replay is not None and self._start is None:
            self._start_state = replay_start(self.env)
        self.task = self._acting(info)
        self._episode = dict(ret=0.0, length=0, completed=0)
        for stream in self.streams.values():
            stream.starting = True
        self._credit.clear()

    def collect(self, steps: int) -> list[TrajectoryChunk]:
        """Take `steps` env steps; returns the chunks completed meanwhile."""
        for _ in range(steps):
            self.step()
        return self.take_chunks()

    def take_chunks(self) -> list[TrajectoryChunk]:
        ready, self._ready = self._ready, []
        return ready

    def step(self) -> None:
        stream = self.streams[self.task]
        policy = self.policies[self.task]
        if len(stream) == 0:
            self._apply_weights(self.task)
            stream.h0, stream.c0 = (s[:, 0].numpy().copy() for s in stream.state)
            stream.version = self.versions[self.task]
        t0 = time.perf_counter()
        obs = torch.as_tensor(self.obs, dtype=torch.float32)[None]
        start = torch.tensor([stream.starting])
        action, logprob, value, stream.state = policy.act(obs, start, stream.state)
        t1 = time.perf_counter()
        next_obs, reward, terminated, truncated, info = self.env.step(action[0].numpy())
        self.timing.env_s += time.perf_counter() - t1
        self.timing.policy_s += t1 - t0
        self.env_steps += 1
        curriculum_limit = self._start is not None and self._episode["length"] + 1 >= self._start.step_limit
        terminated, truncated = bool(terminated), (bool(truncated) or curriculum_limit) and not bool(terminated)
        next_task = self._acting(info)
        switched = next_task != self.task and not (terminated or truncated)
        task_done = switched or bool(info.get("success" if self.single_policy else "task_success", info.get("success", False)))
        truncation_value = self._value(policy, next_obs, stream.state) if truncated else 0.0
        row = dict(obs=self.obs, actions=action[0].numpy(), logprobs=float(logprob[0]), values=float(value[0]),
                   rewards=float(reward), next_task_rewards=0.0, episode_starts=stream.starting,
                   terminated=terminated or switched, truncated=truncated, success=task_done and (terminated or switched),
                   truncation_values=truncation_value)
        for name, v in row.items():
            stream.steps[name].append(v)
        stream.starting = False
        self._episode["ret"] += float(reward)
        self._episode["length"] += 1
        if task_done:
            self._episode["completed"] += 1
            self._book_next_task_reward(self.task, info)
        if switched:
            self._credit[next_task] = (stream, len(stream) - 1)
            self.streams[next_task].starting = True
        self.obs, self.task = next_obs, next_task
        if terminated or truncated:
            stream.episode_stats.append({"return": self._episode["ret"], "length": self._episode["length"],
                                         "success": bool(info.get("success", False)),
                                         "fail": bool(info.get("fail", False)),
                                         "tasks_completed": self._episode["completed"],
                                         **({"start": self._start.meta()} if self._start else {}),
                                         **({"replayed": True} if self._replayed else {})})
            if self._start_state is not None:
                self.start_replay.record(self._start_state, bool(info.get("success", False)))
                self._start_state = None
        if len(stream) >= self.chunk_steps:
            if any(s is stream for s, _ in self._credit.values()):
                stream.held = True
            else:
                self._finish(stream, 0.0 if (terminated or truncated or switched) else None)
        if terminated or truncated:
            self._release_held()
            self._reset()

    def _acting(self, info: dict) -> int:
        """The policy that acts on the current observation: the env's next task, or 1 alone."""
        return 1 if self.single_policy else int(info.get("next_task", self.tasks[0]))

    def _book_next_task_reward(self, task: int, info: dict) -> None:
        """Task `task` completed: credit its return U(task) to the previous task's last step."""
        if task not in self._credit:
            return
        stream, index = self._credit.pop(task)
        stream.steps["next_task_rewards"][index] = float(np.asarray(info["task_return"])[self.tasks.index(task)])
        if stream.held:
            self._finish(stream, 0.0)

    def _release_held(self) -> None:
        """The episode ended: credits still pending will never come (their task did not complete)."""
        self._credit.clear()
        for stream in self.streams.values():
            if stream.held:
                self._finish(stream, 0.0)

    @staticmethod
    def _value(policy: RecurrentPolicy, obs: np.ndarray, state) -> float:
        _, _, value, _ = policy.act(torch.as_tensor(obs, dtype=torch.float32)[None], torch.tensor([False]), state)
        return float(value[0])

    def _finish(self, stream: _Stream, last_value: float | None) -> None:
        """Cut the stream into a chunk. `last_value` None: the stream goes on, bootstrap from the value
        of the next observation (acted by the same policy, from its current hidden state)."""
        if last_value is None:
            last_value = self._value(self.policies[stream.task], self.obs, stream.state)
        arrays = {name: np.asarray(values) for name, values in stream.steps.items()}
        arrays["obs"] = arrays["obs"].astype(np.float32)
        arrays["actions"] = arrays["actions"].astype(np.float32)
        for name in ("logprobs", "values", "rewards", "next_task_rewards", "truncation_values"):
            arrays[name] = arrays[name].astype(np.float32)
        arrays.update(h0=stream.h0, c0=stream.c0, last_value=np.array([last_value], np.float32))
        self._ready.append(TrajectoryChunk(worker_id=self.worker_id, policy_version=stream.version, task=stream.task,
                                           arrays=arrays, episode_stats=stream.episode_stats))
        stream.steps = {name: [] for name in STEP_ARRAYS}
        stream.held, stream.episode_stats = False, []
