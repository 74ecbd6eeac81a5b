"""Recording a demo set: the teleop client (lockstep) and the scripted operator over Zenoh.

The client records the episodes (`demos/episodes.py`) into a folder that `demos.dataset.DemoSet`
reads; `parallel` client-operator pairs record consecutive seed ranges at once.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import shutil
import time
from pathlib import Path

from tqdm import tqdm
from tqdm.contrib.logging import logging_redirect_tqdm

from .. import certs
from ..demos.dataset import DemoSet
from ..transport import TLSConfig, ZenohConfig

log = logging.getLogger("rcgrasp.demos")


def _operator_process(session: str, episodes: int, seed: int, endpoint: str, tls: str | None) -> None:
    from .operator import OperatorConfig, run_operator

    zenoh = ZenohConfig(connect=[endpoint], tls=TLSConfig(tls, "operator") if tls else None)
    run_operator(OperatorConfig(session=session, episodes=episodes, seed=seed, zenoh=zenoh))


def record_demos(out: str | Path, episodes: int = 50, seed: int = 0, endpoint: str = "tcp/127.0.0.1:7447",
                 session: str = "demos", tls: str | None = None, parallel: int = 1, cup: str = "default",
                 pointcloud_every: int | None = None) -> dict:
    """Run the teleop client (lockstep) and the scripted operator (its own process) over Zenoh;
    with `tls` (the lab's certificate folder) both join as their roles' certificates. `parallel`
    client-operator pairs record consecutive seed ranges at once (the client is one busy core:
    env, IK, point clouds and pose estimates), numbered as one sequential recording would be.
    `cup`: the env's `cup=` (a set draws each episode's shape from its seed). `pointcloud_every`:
    the client's (`TeleopConfig.pointcloud_every`; None: its default, 0: no clouds and no pose
    estimates, for a set that only trains policies on the pose state)."""
    if parallel > 1 and episodes > 1:
        return _record_in_parallel(Path(out), episodes, seed, endpoint, session, tls, min(parallel, episodes), cup,
                                   pointcloud_every)
    _record_part(Path(out), episodes, seed, endpoint, session, tls, cup, pointcloud_every, progress=True)
    return DemoSet(out).summary()


def _record_part(out: Path, episodes: int, seed: int, endpoint: str, session: str, tls: str | None,
                 cup: str = "default", pointcloud_every: int | None = None, progress: bool = False) -> None:
    """One client-operator pair recording episodes with seeds `seed`.. into `out`."""
    from .client import TeleopClient
    from .config import TeleopConfig

    if tls:  # here, not in the operator's process, where a missing certificate would leave the client waiting
        for role in ("teleop", "operator"):
            certs.identity(tls, role)
    zenoh = ZenohConfig(listen=[endpoint], tls=TLSConfig(tls, "teleop") if tls else None)
    clouds = {} if pointcloud_every is None else {"pointcloud_every": pointcloud_every}
    client = TeleopClient(TeleopConfig(session=session, out=out, seed=seed, cup=cup, lockstep=True, max_episodes=episodes,
                                       zenoh=zenoh, operator_id="scripted", **clouds))
    operator = mp.get_context("spawn").Process(target=_operator_process, args=(session, episodes, seed, endpoint, tls),
                                               daemon=True)
    operator.start()
    t0 = time.monotonic()
    try:
        with logging_redirect_tqdm(), tqdm(total=episodes, desc="demos", unit="episode", dynamic_ncols=True,
                                           disable=not progress) as bar:
            def on_episode(record: dict) -> None:
                bar.update(1)
                bar.set_postfix(successful=sum(f["success"] for f in client.finished))
            finished = client.run(on_episode=on_episode)
    finally:
        operator.join(timeout=10)
        if operator.is_alive():
            operator.terminate()
    successes = sum(f["success"] for f in finished)
    log.info("recorded %d episodes (%d successful) in %.0f s -> %s", len(finished), successes,
             time.monotonic() - t0, out)


PARTS = ".parts"
"""where parallel recorders write before their episodes join the set (cleared at each start)"""


def _record_in_parallel(out: Path, episodes: int, seed: int, endpoint: str, session: str, tls: str | None,
                        parallel: int, cup: str, pointcloud_every: int | None = None) -> dict:
    """`parallel` recorders on consecutive seed ranges, each into its own folder under `.parts/`
    (this process records the first range, with the progress bar); then their files are renamed
    into `out` in seed order, after any episodes already there (a resumed recording)."""
    from ..transport import free_loopback_endpoint

    parts = out / PARTS
    shutil.rmtree(parts, ignore_errors=True)  # a killed parallel recording's leftovers are redone
    sizes = [episodes // parallel + (i < episodes % parallel) for i in range(parallel)]
    starts = [seed + sum(sizes[:i]) for i in range(parallel)]
    context = mp.get_context("spawn")
    others = [context.Process(target=_record_part, args=(parts / str(i), sizes[i], starts[i], free_loopback_endpoint(),
                                                          f"{session}-{i}", tls, cup, pointcloud_every))
              for i in range(1, parallel)]
    for process in others:
        process.start()
    try:
        _record_part(parts / "0", sizes[0], starts[0], endpoint, f"{session}-0", tls, cup, pointcloud_every, progress=True)
    finally:
        for process in others:
            process.join()
    failed = [p.exitcode for p in others if p.exitcode != 0]
    if failed:
        raise RuntimeError(f"{len(failed)} of {parallel} demo recorders failed (exit codes {failed}); the episodes "
                           f"recorded so far are in {parts}")
    number = max((int(p.stem.split("_")[1]) for p in out.glob("episode_*.mcap") if p.stem[8:].isdigit()), default=-1) + 1
    for i in range(parallel):
        for path in sorted((parts / str(i)).glob("episode_*.mcap")):
            path.rename(out / f"episode_{number:04d}.mcap")
            number += 1
    shutil.rmtree(parts, ignore_errors=True)
    return DemoSet(out).summary()
