"""The run's demo set, its first phase: recorded by the scripted operator into the run directory
unless one was given, and checked for the cup's grasp before any task trains on it."""

from __future__ import annotations

import logging
from pathlib import Path

from ms_rcgrasp.demos.dataset import DemoSet, set_aside_unreadable
from ms_rcgrasp.teleop.record import record_demos
from ms_rcgrasp.transport import free_loopback_endpoint

from .config import OrchestratorConfig
from .run_state import RunState, resolved_path, stored_path

log = logging.getLogger("rcgrasp.orchestrator")


def prepare_demo_set(run_dir: Path, state: RunState, config: OrchestratorConfig, recorders: int) -> str:
    """Record what is missing of the preset's set (with `recorders` client-operator pairs), set
    `state.demos` and `state.demo_mean_steps`; returns the run's note on the set."""
    if state.demos is None:
        folder = run_dir / "demos"
        # a run killed while recording resumes after its last complete episode (env seeds go on
        # from there; the operator's noise stream starts anew, so those episodes differ from an
        # uninterrupted run's)
        have = set_aside_unreadable(folder)
        missing = config.demo_episodes - have
        if missing > 0:
            log.info("recording %d demonstrations with the scripted operator -> %s%s", missing, folder,
                     f" ({have} recorded before the restart)" if have else "")
            record_demos(folder, episodes=missing, seed=config.demo_seed + have, endpoint=free_loopback_endpoint(),
                         parallel=max(1, recorders), pointcloud_every=config.demo_pointcloud_every,
                         cup=config.train.env.kwargs.get("cup", "default"))
        state.demos = stored_path(run_dir, folder)
    demos = DemoSet(resolved_path(run_dir, state.demos))
    demos.require_grasp(cup=config.train.env.kwargs.get("cup", "default"))  # a set for another grasp fails here
    summary = demos.summary()
    state.demo_mean_steps = summary["mean_episode_steps"]
    return (f"demos: {summary['successful']} successful of {summary['episodes']} in {state.demos}, "
            f"{summary['mean_episode_steps']:.0f} steps per successful episode")
