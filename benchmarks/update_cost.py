"""What one learner update costs per env step: the `quick` and `goal` presets' (1024-step batches, 2
minibatches x 4 epochs, with and without GAIL) against the pipeline benchmark's shape (1024-step
batches, 4 x 4), in one process.

Where a training run loses throughput against `benchmarks/pipeline.py` (issue 20's speed
criterion): if a preset's updates cost more learner time per env step, its learner takes
more of the 2 cores from the workers. Both learners update the paper's network (3 x 256 LSTM) on
the same synthetic chunks (random observations and actions: the cost of an update does not depend
on their values) with one torch thread, as a distributed learner runs; the KL stop is off so that
every minibatch step is taken. The GAIL row uses the demo set for the discriminator, the way a
GAIL stage does.

    python benchmarks/update_cost.py --demos runs/demos50 [--repeats 3]

writes benchmarks/results/update_cost.json.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from ms_rcgrasp.messages import TrajectoryChunk
from ms_rcgrasp.results import write_results
from ms_rcgrasp.rl.config import TrainConfig
from ms_rcgrasp.rl.learner import Learner
from orchestrator.config import OrchestratorConfig
from orchestrator.provenance import source_commit

sys.path.insert(0, str(Path(__file__).resolve().parent))
from pipeline import config as pipeline_config  # noqa: E402

RESULT = Path(__file__).resolve().parent / "results" / "update_cost.json"
TASK = 1


def synthetic_chunks(config: TrainConfig, obs_dim: int, seed: int = 0) -> list[TrajectoryChunk]:
    """One batch of `config`'s shape: chunks of `chunk_steps` steps, one episode start each."""
    rng = np.random.default_rng(seed)
    t, layers, hidden = config.chunk_steps, config.policy.layers, config.policy.hidden
    chunks = []
    for _ in range(config.batch_chunks):
        zeros, flags = np.zeros(t, np.float32), np.zeros(t, bool)
        arrays = dict(obs=rng.normal(size=(t, obs_dim)).astype(np.float32),
                      actions=rng.uniform(-1, 1, size=(t, config.policy.action_dim)).astype(np.float32),
                      logprobs=np.full(t, -5.0, np.float32), values=rng.normal(size=t).astype(np.float32),
                      rewards=rng.normal(size=t).astype(np.float32), next_task_rewards=zeros,
                      episode_starts=flags.copy(), terminated=flags, truncated=flags, success=flags,
                      truncation_values=zeros, h0=np.zeros((layers, hidden), np.float32),
                      c0=np.zeros((layers, hidden), np.float32), last_value=np.zeros(1, np.float32))
        arrays["episode_starts"][0] = True
        chunks.append(TrajectoryChunk("bench", 0, TASK, arrays))
    return chunks


def update_cost(label: str, config: TrainConfig, mix: dict[str, float], repeats: int) -> dict:
    """Median seconds of `repeats` updates after a warm-up one, per batch and per env step."""
    learner = Learner(config, (TASK,)).task_learners[TASK]
    learner.set_mix(**mix)
    learner.critic_only_until = 0  # time PPO's full update, not the value-only warm-up
    chunks = synthetic_chunks(config, learner.policy.config.obs_dim)
    learner.update(chunks)
    seconds = []
    for _ in range(repeats):
        start = time.perf_counter()
        stats = learner.update(chunks)
        seconds.append(time.perf_counter() - start)
    batch = config.batch_steps
    row = dict(label=label, batch_steps=batch, minibatches=config.ppo.minibatches, epochs=config.ppo.epochs,
               gail=mix.get("gail", 0.0) > 0, minibatch_steps=stats["ppo/minibatch_steps"],
               seconds_per_update=float(np.median(seconds)), ms_per_env_step=1000 * float(np.median(seconds)) / batch)
    print(f"{label:44s} {row['seconds_per_update']:6.2f} s per {batch}-step update, "
          f"{row['ms_per_env_step']:.2f} ms per env step", flush=True)
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--demos", required=True, help="a demo set (the GAIL row's discriminator learns from it)")
    parser.add_argument("--repeats", type=int, default=3, help="timed updates per shape (the median is reported)")
    parser.add_argument("--quick", action="store_true", help="one timed update per shape (the tests' mode)")
    parser.add_argument("--out", type=Path, default=RESULT)
    args = parser.parse_args()
    if args.quick:
        args.repeats = 1
    torch.set_num_threads(1)
    preset = OrchestratorConfig.preset_config("quick").train  # the goal preset's PPO shape too (its tests say so)
    preset = replace(preset, demos=args.demos, ppo=replace(preset.ppo, target_kl=None),
                     env=replace(preset.env, env_id="RCGrasp-FaceGraspDirection-v1"))
    shape = f"{preset.batch_chunks * preset.chunk_steps} steps, {preset.ppo.minibatches} x {preset.ppo.epochs}"
    rows = [update_cost("pipeline benchmark (1024 steps, 4 x 4)", pipeline_config(1024, threads=1), dict(env=1.0),
                        args.repeats),
            update_cost(f"quick / goal presets, env reward ({shape})", preset, dict(env=1.0, gail=0.0), args.repeats),
            update_cost(f"quick / goal presets, GAIL + env ({shape})", preset, dict(env=1.0, gail=0.05), args.repeats)]
    reference = rows[0]["ms_per_env_step"]
    for row in rows:
        row["vs_pipeline"] = row["ms_per_env_step"] / reference
        print(f"{row['label']:44s} {row['vs_pipeline']:.2f}x the pipeline benchmark's learner time per env step")
    out = dict(rows=rows, commit=source_commit(), machine=f"{platform.machine()}, torch {torch.__version__}, 1 thread",
               command=" ".join(["python", *sys.argv]))
    write_results(args.out, out)


if __name__ == "__main__":
    main()
