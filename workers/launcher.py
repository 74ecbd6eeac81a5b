"""Start a learner and N rollout workers as local processes (multiprocessing, spawn) and stop them.

Spawn, not fork: SAPIEN, torch and Zenoh all hold threads and native state that a forked child
must not inherit. The learner listens on `endpoint`; workers connect to it. `stop()` asks nicely
(SIGTERM: workers finish their step and undeclare) and kills what does not exit in time.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os

from multiprocessing.process import BaseProcess
from pathlib import Path

from ms_rcgrasp.rl.config import TrainConfig
from ms_rcgrasp.transport import DEFAULT_ENDPOINT, RunSecurity

from .learner import LearnerNode, LearnerNodeConfig
from .rollout import WorkerConfig, run_worker

log = logging.getLogger("rcgrasp.launcher")


def _learner_main(config_json: str, node: LearnerNodeConfig) -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    import torch

    config = TrainConfig.from_json(config_json)
    torch.set_num_threads(config.torch_threads)
    learner = LearnerNode(config, node)
    try:
        learner.run()
    finally:
        learner.close()


def start_worker(run: str, endpoint: str, worker_id: str, security: RunSecurity = RunSecurity(), **kwargs) -> BaseProcess:
    """A rollout worker process of this one's: it waits for the learner as long as we live."""
    kwargs.setdefault("connect_timeout_s", None)
    config = WorkerConfig(run=run, worker_id=worker_id, zenoh=security.worker([endpoint]), parent_pid=os.getpid(),
                          **kwargs)
    process = mp.get_context("spawn").Process(target=run_worker, args=(config,), name=worker_id, daemon=True)
    process.start()
    return process


def stop_processes(processes: list[BaseProcess], timeout_s: float = 10.0) -> None:
    for p in processes:
        if p.is_alive():
            p.terminate()
    for p in processes:
        p.join(timeout_s)
        if p.is_alive():
            log.warning("%s did not stop within %.0f s: killing it", p.name, timeout_s)
            p.kill()
            p.join()


def train_distributed(config: TrainConfig, workers: int = 2, out: str | Path | None = None, run: str = "main",
                      listen: str = DEFAULT_ENDPOINT, on_update=None, timeout_s: float | None = None,
                      security: RunSecurity = RunSecurity()) -> dict:
    """The learner in this process, `workers` spawned local workers connecting to it (0: only
    workers started elsewhere with `python -m workers.rollout --connect ...`). Saves the final
    learner state to `out/learner.pt`; returns the learner's summary."""
    import torch

    torch.set_num_threads(config.torch_threads)
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "config.json").write_text(config.to_json())
    node = LearnerNode(config, LearnerNodeConfig(run=run, zenoh=security.learner([listen]),
                                                 out=None if out is None else str(out)))
    connect = listen.replace("0.0.0.0", "127.0.0.1")
    processes = [start_worker(run, connect, f"worker-{i}", security) for i in range(workers)]
    try:
        summary = node.run(on_update=on_update, timeout_s=timeout_s, local_workers=processes)
        if out is not None:
            torch.save({task: t.state_dict() for task, t in node.learner.task_learners.items()}, Path(out) / "learner.pt")
    finally:
        stop_processes(processes)
        node.close()
    return summary


class LocalCluster:
    """`with LocalCluster(config, workers=2, out=dir) as cluster: cluster.wait()`."""

    def __init__(self, config: TrainConfig, workers: int = 2, run: str = "main", endpoint: str = DEFAULT_ENDPOINT,
                 out: str | Path | None = None, security: RunSecurity = RunSecurity()):
        self.config, self.n_workers, self.run, self.endpoint = config, workers, run, endpoint
        self.security = security
        self.out = None if out is None else Path(out)
        self.learner: BaseProcess | None = None
        self.workers: list[BaseProcess] = []

    def start(self) -> "LocalCluster":
        if self.out:
            self.out.mkdir(parents=True, exist_ok=True)
        node = LearnerNodeConfig(run=self.run, zenoh=self.security.learner([self.endpoint]),
                                 out=str(self.out) if self.out else None)
        ctx = mp.get_context("spawn")
        self.learner = ctx.Process(target=_learner_main, args=(self.config.to_json(), node), name="learner", daemon=True)
        self.learner.start()
        self.workers = [self.add_worker(f"worker-{i}") for i in range(self.n_workers)]
        return self

    def add_worker(self, worker_id: str, **kwargs) -> BaseProcess:
        return start_worker(self.run, self.endpoint, worker_id, self.security, **kwargs)

    def wait(self, timeout_s: float | None = None) -> int | None:
        """Wait for the learner to finish its budget; returns its exit code (None: still running)."""
        assert self.learner is not None, "start() first"
        self.learner.join(timeout_s)
        return self.learner.exitcode

    def stop(self) -> None:
        stop_processes(self.workers)
        if self.learner is not None:
            stop_processes([self.learner])

    def __enter__(self) -> "LocalCluster":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()



