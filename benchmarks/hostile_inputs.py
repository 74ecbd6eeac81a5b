"""Hostile inputs for the fault drills (`faults.py`): the fuzz corpus over every decoder, and a
worker certificate's well-formed but hostile chunks through the learner's checks and update."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np


def fuzz_corpus(n: int, demos: Path, rng: np.random.Generator) -> dict:
    """Random and mutated inputs to every decoder; anything but a result or its documented error is a crash."""
    from ms_rcgrasp.messages import MessageError, WeightsMessage, decode, encode
    from ms_rcgrasp.tasks.initial_states import InitialStatePool
    from ms_rcgrasp.teleop.protocol import ProtocolError, TargetMessage, decode_target
    from ms_rcgrasp.teleop.protocol import encode as encode_teleop
    from ms_rcgrasp.demos.episodes import RecordingError, read_episode
    from orchestrator import checkpoints

    def mutate(data: bytes) -> bytes:
        out = bytearray(data)
        for _ in range(int(rng.integers(1, 8))):
            out[int(rng.integers(len(out)))] = int(rng.integers(256))
        return bytes(out[: int(rng.integers(1, len(out) + 1))]) if rng.random() < 0.3 else bytes(out)

    with tempfile.TemporaryDirectory() as folder:
        pool_path = Path(folder) / "pool.npz"
        InitialStatePool(np.zeros((3, 8)), np.tile([0.0, 0, 0, 1, 0, 0, 0], (3, 1))).save(pool_path)

        def in_file(name: str, data: bytes) -> Path:
            path = Path(folder) / name
            path.write_bytes(data)
            return path

        seeds = {
            "messages.decode": (encode(WeightsMessage(1, 1, {"w": np.ones(4, np.float32)})), decode, MessageError),
            "teleop target": (encode_teleop(TargetMessage(1, 0.0, (0.3, 0, 0.2), (1.0, 0, 0, 0), 0.5)), decode_target,
                              ProtocolError),
            "MCAP episode": (sorted(demos.glob("episode_*.mcap"))[0].read_bytes(),
                             lambda b: read_episode(in_file("episode_0000.mcap", b)), RecordingError),
            "initial-state pool": (pool_path.read_bytes(), lambda b: InitialStatePool.load(in_file("p.npz", b)), ValueError),
            "checkpoint": (b"\x80\x02}q\x00.", lambda b: (in_file(checkpoints.CHECKPOINT, b), checkpoints.load(Path(folder))),
                           ValueError),
        }
        crashes: dict[str, list[str]] = {name: [] for name in seeds}
        for name, (valid, decoder, error) in seeds.items():
            for i in range(n):
                data = mutate(valid) if i % 2 else rng.bytes(int(rng.integers(0, 2048)))
                try:
                    decoder(data)
                except error:
                    pass
                except Exception as exc:  # noqa: BLE001  (what this counts)
                    crashes[name].append(f"{type(exc).__name__}: {str(exc)[:120]}")
    return dict(fuzz_inputs=n * len(seeds), fuzz_crashes=sum(len(c) for c in crashes.values()),
                fuzz_crash_examples={k: v[:3] for k, v in crashes.items() if v})


def learner_drill(n: int, rng: np.random.Generator) -> dict:
    """Hostile chunks through decode -> the learner's checks -> its update, as a worker certificate
    could send them: other dtypes and shapes, values out of bounds, forged statistics, forged ids.
    A crash is any exception out of `submit` or `step`; a forged statistic is accepted when the
    learner books more episodes than the honest chunks ended, a forged id when a message claiming
    another worker than its key's reaches the learner."""
    from ms_rcgrasp.messages import MessageError, TrajectoryChunk, decode, encode
    from ms_rcgrasp.rl.config import PPOConfig, TrainConfig
    from ms_rcgrasp.rl.learner import Learner
    from ms_rcgrasp.rl.policy import PolicyConfig
    from ms_rcgrasp.transport import ZenohConfig, free_loopback_endpoint
    from workers.learner import LearnerNode, LearnerNodeConfig

    config = TrainConfig(policy=PolicyConfig(hidden=16, layers=1), policy_variant="pose63", chunk_steps=8,
                         batch_chunks=2, ppo=PPOConfig(minibatches=1, epochs=1))
    learner = Learner(config, (1,))

    def honest() -> TrajectoryChunk:
        a = {k: np.zeros(8, np.float32) for k in ("logprobs", "values", "rewards", "next_task_rewards", "truncation_values")}
        a.update({k: np.zeros(8, bool) for k in ("episode_starts", "terminated", "truncated", "success")},
                 obs=rng.normal(size=(8, 63)).astype(np.float32), actions=np.zeros((8, 7), np.float32),
                 h0=np.zeros((1, 16), np.float32), c0=np.zeros((1, 16), np.float32), last_value=np.zeros(1, np.float32))
        a["episode_starts"][0] = a["terminated"][3] = a["success"][3] = True
        a["rewards"][:4] = 2.5
        return TrajectoryChunk("w1", learner.task_learners[1].version, 1, a,
                               episode_stats=[{"return": 10.0, "length": 4, "success": True}])

    def hostile() -> tuple[str, TrajectoryChunk]:
        chunk, kind = honest(), ["dtype", "shape", "range", "stats", "flags"][int(rng.integers(5))]
        a = chunk.arrays
        if kind == "dtype":
            name = ["obs", "rewards", "h0", "actions"][int(rng.integers(4))]
            a[name] = a[name].astype(np.float64 if rng.random() < 0.5 else np.int64)
        elif kind == "shape":
            a["obs"] = np.zeros((8, int(rng.integers(1, 80))), np.float32)
        elif kind == "range":
            a[["rewards", "actions", "values", "c0"][int(rng.integers(4))]] *= 0
            a["rewards"][:] = float(10 ** rng.uniform(4, 30))
        elif kind == "stats":
            chunk.episode_stats = [{"return": float(rng.uniform(-1e4, 1e4)), "length": int(rng.integers(1, 400)),
                                    "success": True}] * int(rng.integers(1, 50))
        else:
            a["success"][:] = True
        return kind, chunk

    inputs = rejections = crashes = 0
    honest_episodes = 0
    for i in range(n):
        kind, chunk = ("honest", honest()) if i % 4 == 0 else hostile()
        inputs += 1
        try:
            message = decode(encode(chunk), expect="trajectory")
        except MessageError:
            rejections += 1
            continue
        try:
            before = learner.episodes_seen
            problem = learner.submit(message)
            booked = learner.episodes_seen - before
            honest_episodes += 1 if kind == "honest" else 0
            rejections += problem is not None or (kind == "stats" and booked < len(chunk.episode_stats))
            learner.step()
        except Exception:  # noqa: BLE001  (what this counts)
            crashes += 1
    forged_stats = learner.episodes_seen - honest_episodes  # honest chunks end one episode each; the rest claim more
    node = LearnerNode(config, LearnerNodeConfig(run="drill", zenoh=ZenohConfig(listen=[free_loopback_endpoint()])),
                       tasks=(1,))
    try:
        claims = ["w2", "learner", "w1"]
        for claim in claims:
            chunk = honest()
            chunk.worker_id = claim
            node._handle("trajectory", "rcgrasp/drill/trajectory/w1/w1", encode(chunk))
        forged_ids = sum(1 for name in node.workers if name != "w1/w1")  # certificate w1, worker w1: the honest one
    finally:
        node.close()
    return dict(learner_inputs=inputs, learner_rejections=rejections, learner_update_crashes=crashes,
                forged_stats_accepted=forged_stats, forged_ids_accepted=forged_ids,
                learner_updates=learner.task_learners[1].updates)
