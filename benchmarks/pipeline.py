"""End-to-end training throughput: learner + 2 workers over Zenoh vs our synchronous trainer vs
sb3-contrib's RecurrentPPO, on the same env and network, in one command.

All three train `RCGrasp-FaceGraspDirection-v1` (CPU sim, pd_joint_vel, 63-dim state) with the
paper's network (3 LSTM layers of 256, Gaussian head, value head) and the same work per env
step: 1024 env steps per update, 4 epochs x 4 minibatches, and no early stop on either side
(our trainer's KL stop is off here, as RecurrentPPO has none), so every row reports its gradient
steps per 1k env steps to show it. Env steps per second count steps learned from, from the first
collected step to the end of the budget (process start-up and env construction excluded for all
three); the distributed row also from its launch, worker start-up included. The sync trainer gets
both cores' threads; each distributed process gets one. RecurrentPPO runs through ManiSkill's
`CPUGymWrapper`, the way a user would drop our env into it, with one LSTM shared by actor and
critic like ours.

    python benchmarks/pipeline.py [--steps 16384] [--sync-steps 8192] [--sb3-steps 4096] [--tls DIR]
    (or: rcgrasp bench pipeline)

writes benchmarks/results/pipeline.json; the README's table quotes it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import torch

from ms_rcgrasp.rl.config import EnvConfig, PPOConfig, TrainConfig
from ms_rcgrasp.rl.rollout import make_env
from ms_rcgrasp.rl.trainer import SyncTrainer
from ms_rcgrasp.results import write_results
from ms_rcgrasp.transport import (RunSecurity, add_security_arguments, free_loopback_endpoint,
                                  security_from_arguments)
from workers.launcher import LocalCluster

RESULT = Path(__file__).resolve().parent / "results" / "pipeline.json"
ENV = EnvConfig(env_id="RCGrasp-FaceGraspDirection-v1")


EPOCHS, MINIBATCHES, BATCH_STEPS = 4, 4, 1024


def config(steps: int, threads: int) -> TrainConfig:
    return TrainConfig(env=ENV, ppo=PPOConfig(epochs=EPOCHS, minibatches=MINIBATCHES, target_kl=None), chunk_steps=64,
                       batch_chunks=BATCH_STEPS // 64, total_env_steps=steps, torch_threads=threads)


def gradient_steps_per_1k(stats: list[dict], env_steps: float) -> float:
    """Minibatch steps actually taken (value-only warm-up steps included) per 1000 env steps learned from."""
    steps = sum(s.get("ppo/minibatch_steps", EPOCHS * MINIBATCHES) for s in stats)
    return 1000 * steps / env_steps


def distributed(steps: int, workers: int, security: RunSecurity = RunSecurity()) -> dict:
    """Learner + workers on loopback; with `security.tls` over TLS with access control, as a
    multi-host run would be (what the encryption costs shows against a plain run)."""
    with tempfile.TemporaryDirectory() as out:
        launched = time.perf_counter()
        with LocalCluster(config(steps, threads=1), workers=workers, run="bench", endpoint=free_loopback_endpoint(),
                          out=out, security=security) as cluster:
            code = cluster.wait(timeout_s=1800)
            from_launch = time.perf_counter() - launched
        if code != 0:
            raise RuntimeError(f"the learner exited with {code}")
        summary = json.loads((Path(out) / "summary.json").read_text())
        stats = [json.loads(line) for line in (Path(out) / "stats.jsonl").read_text().splitlines()]
    return dict(env_steps=summary["env_steps"], seconds=summary["time/elapsed_s"],
                steps_per_s=summary["time/env_steps_per_s"], seconds_from_launch=from_launch,
                steps_per_s_from_launch=summary["env_steps"] / from_launch,
                gradient_steps_per_1k=gradient_steps_per_1k(stats, summary["env_steps"]),
                encode_publish_share=summary["encode_publish_share"], lag_mean=summary["lag/mean"],
                dropped_chunks=summary["dropped_chunks"])


def synchronous(steps: int) -> dict:
    trainer = SyncTrainer(config(steps, threads=os.cpu_count() or 1))
    t0 = time.perf_counter()
    history = trainer.run()
    seconds = time.perf_counter() - t0
    trainer.close()
    timing = trainer.collector.timing
    return dict(env_steps=trainer.learner.env_steps, seconds=seconds, steps_per_s=trainer.learner.env_steps / seconds,
                gradient_steps_per_1k=gradient_steps_per_1k(history, trainer.learner.env_steps),
                acting_share=(timing.env_s + timing.policy_s) / seconds)


def recurrent_ppo(steps: int) -> dict:
    from sb3_contrib import RecurrentPPO

    torch.set_num_threads(os.cpu_count() or 1)
    env = make_env(ENV)
    model = RecurrentPPO("MlpLstmPolicy", env, n_steps=BATCH_STEPS, batch_size=BATCH_STEPS // MINIBATCHES, n_epochs=EPOCHS,
                         learning_rate=3e-4, target_kl=None,
                         policy_kwargs=dict(lstm_hidden_size=256, n_lstm_layers=3, shared_lstm=True,
                                            enable_critic_lstm=False, net_arch=[]), verbose=0, device="cpu")
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    seconds = time.perf_counter() - t0
    env.close()
    updates = model.num_timesteps // BATCH_STEPS  # SB3 collects whole rollouts of n_steps
    return dict(env_steps=model.num_timesteps, seconds=seconds, steps_per_s=model.num_timesteps / seconds,
                gradient_steps_per_1k=1000 * updates * EPOCHS * MINIBATCHES / model.num_timesteps)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=16384, help="distributed run's env steps")
    parser.add_argument("--sync-steps", type=int, default=8192)
    parser.add_argument("--sb3-steps", type=int, default=4096)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="a short run of every measurement (tests)")
    parser.add_argument("--out", type=Path, default=RESULT)
    add_security_arguments(parser, local_workers=True)
    args = parser.parse_args()
    if args.quick:
        args.steps, args.sync_steps, args.sb3_steps = 2048, 1024, 1024
    print(f"distributed: learner + {args.workers} workers, {args.steps} env steps ...", flush=True)
    dist = distributed(args.steps, args.workers, security_from_arguments(args))
    print(f"  {dist['steps_per_s']:.0f} env steps/s", flush=True)
    print(f"synchronous trainer, {args.sync_steps} env steps ...", flush=True)
    sync = synchronous(args.sync_steps)
    print(f"  {sync['steps_per_s']:.0f} env steps/s", flush=True)
    print(f"sb3-contrib RecurrentPPO (3 x 256 LSTM), {args.sb3_steps} env steps ...", flush=True)
    sb3 = recurrent_ppo(args.sb3_steps)
    print(f"  {sb3['steps_per_s']:.0f} env steps/s", flush=True)
    result = dict(
        ratio=dist["steps_per_s"] / sync["steps_per_s"],
        ratio_vs_recurrent_ppo=dist["steps_per_s"] / sb3["steps_per_s"],
        ratio_from_launch=dist["steps_per_s_from_launch"] / sync["steps_per_s"],
        encode_publish_share=dist["encode_publish_share"],
        distributed=dist, synchronous=sync, recurrent_ppo=sb3,
        env=ENV.env_id, network="LSTM 3 x 256, Gaussian + value heads", workers=args.workers, tls=bool(args.tls),
        machine=f"{platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}",
    )
    print(f"distributed / synchronous: {result['ratio']:.2f}x   distributed / RecurrentPPO: "
          f"{result['ratio_vs_recurrent_ppo']:.2f}x   encode+publish share of worker time: "
          f"{100 * result['encode_publish_share']:.2f}%")
    print("gradient steps per 1k env steps: " + ", ".join(f"{name} {row['gradient_steps_per_1k']:.1f}"
                                                      for name, row in (("distributed", dist), ("synchronous", sync),
                                                                        ("RecurrentPPO", sb3))))
    print(f"distributed from launch (worker start-up included): {dist['steps_per_s_from_launch']:.0f} env steps/s")
    write_results(args.out, result)


if __name__ == "__main__":
    main()
