"""Fault drills: kills, a dropped learner session, rogue peers and the fuzz corpus, on loopback.

1. **Kills.** The smoke curriculum is killed with SIGKILL (the orchestrator and everything it
   started, or one worker alone) at `--kills` random moments across its stages and resumed each
   time; it must finish, list each update once in `stats.jsonl`, and switch through the same
   sequence of stages as an uninterrupted run.
2. **A dropped session.** A learner with two workers whose Zenoh session is closed and reopened
   mid-run (same endpoint): the workers reconnect and the learner reaches its budget.
3. **Rogue peers** against a TLS run: no certificate, a certificate from another CA, a plain
   `tcp/` peer, and a valid worker certificate putting on the learner's keys (`control`,
   `weights/*`); each must deliver nothing that the learner or a worker receives.
4. **The fuzz corpus**: the decoders of `tests/test_fuzz.py` on `--fuzz` random and mutated inputs
   each; any outcome other than a valid result or the documented error counts as a crash
   (`hostile_inputs.py`, with drill 5).

    python benchmarks/faults.py [--kills 10] [--fuzz 2000] [--quick]    (or: rcgrasp bench faults)

writes benchmarks/results/faults.json: kills, kills_survived, duplicate_stats_lines,
rogue_attempts, rogue_refused, fuzz_inputs, fuzz_crashes, learner_inputs, learner_rejections,
learner_update_crashes, forged_stats_accepted, forged_ids_accepted, learner_crashes, worker_crashes.

5. **Hostile chunks through the learner**: a worker certificate's well-formed messages with other
   dtypes and shapes, values out of bounds, forged statistics and forged ids, through decode, the
   learner's checks and its update (`learner_drill`).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ms_rcgrasp.results import write_results

sys.path.insert(0, str(Path(__file__).resolve().parent))
from hostile_inputs import fuzz_corpus, learner_drill  # noqa: E402

RESULT = Path(__file__).resolve().parent / "results" / "faults.json"
REPO = Path(__file__).resolve().parents[1]


def _train(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "orchestrator", "train", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True, cwd=REPO)


def _stages(run_dir: Path) -> list[tuple[int, str, str]]:
    path = run_dir / "switches.jsonl"
    return [(s["task"], s["source"], s["target"]) for s in map(json.loads, path.read_text().splitlines())] if path.exists() else []


def _updates(run_dir: Path) -> list[tuple[int, int]]:
    lines = []
    for line in (run_dir / "stats.jsonl").read_text().splitlines():
        try:
            s = json.loads(line)
        except json.JSONDecodeError:
            continue
        lines.append((s["task"], s["env_steps"]))
    return lines


def _worker_pids(root_pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(root_pid)], capture_output=True, text=True).stdout.split()
    return [int(p) for p in out]


def kill_drill(demos: Path, kills: int, work: Path, rng: random.Random) -> dict:
    """The smoke curriculum uninterrupted, then again with `kills` SIGKILLs and resumes."""
    reference = work / "reference"
    proc = _train(["--preset", "smoke", "--run-dir", str(reference), "--demos", str(demos)])
    t0 = time.monotonic()
    proc.wait(timeout=1800)
    uninterrupted_s = time.monotonic() - t0
    expected = _stages(reference)
    run_dir, survived, worker_kills = work / "killed", 0, 0
    proc = _train(["--preset", "smoke", "--run-dir", str(run_dir), "--demos", str(demos)])
    for k in range(kills):
        time.sleep(rng.uniform(0.2, 1.0) * uninterrupted_s / kills + 5.0)
        if proc.poll() is not None:
            break
        workers = _worker_pids(proc.pid)
        if workers and k % 3 == 2:  # now and then a worker alone: the run must go on without a resume
            os.kill(rng.choice(workers), signal.SIGKILL)
            worker_kills += 1
            survived += 1
            continue
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        proc = _train(["--resume", str(run_dir)])
        survived += 1
    code = proc.wait(timeout=1800)
    updates = _updates(run_dir)
    finished = code == 0 and (run_dir / "report.md").exists()
    return dict(kills=kills, worker_kills=worker_kills, kills_survived=survived if finished else 0, finished=finished,
                duplicate_stats_lines=len(updates) - len(set(updates)), same_stages=_stages(run_dir) == expected,
                uninterrupted_s=round(uninterrupted_s))


class _SessionDrop(Exception):
    """Raised from the learner's update callback: leaves its loop the way a crash or a lost
    network does, without the `stop` a finished run sends its workers."""


def session_drill() -> dict:
    """Drop the learner's session at half its budget (no goodbye to the workers), reopen one on
    the same endpoint with the same learner, and require that both workers feed it again."""
    from ms_rcgrasp.rl.config import EnvConfig, PPOConfig, TrainConfig
    from ms_rcgrasp.rl.policy import PolicyConfig
    from ms_rcgrasp.transport import ZenohConfig, free_loopback_endpoint, open_session
    from workers.launcher import start_worker, stop_processes
    from workers.learner import LearnerNode, LearnerNodeConfig

    endpoint = free_loopback_endpoint()
    config = TrainConfig(env=EnvConfig(env_id="RCGrasp-FaceGraspDirection-v1", kwargs={"step_limit": 30}),
                         policy=PolicyConfig(hidden=16, layers=1), policy_variant="pose63", chunk_steps=16,
                         batch_chunks=2, ppo=PPOConfig(minibatches=1, epochs=1), total_env_steps=1024)
    workers = [start_worker("drop", endpoint, f"worker-{i}") for i in range(2)]
    try:
        first = LearnerNode(config, LearnerNodeConfig(run="drop", zenoh=ZenohConfig(listen=[endpoint]), log_updates=False))

        def drop_at_half(task: int, stats: dict) -> None:
            if first.learner.env_steps >= config.total_env_steps // 2:
                raise _SessionDrop

        try:
            first.run(on_update=drop_at_half, timeout_s=120.0, local_workers=workers)
        except _SessionDrop:
            pass
        before = first.learner.env_steps
        if before >= config.total_env_steps:
            raise RuntimeError("the drill's learner used its whole budget before the drop")
        learner = first.learner
        first.close()
        time.sleep(3.0)
        session = open_session(ZenohConfig(listen=[endpoint]))
        second = LearnerNode(config, LearnerNodeConfig(run="drop", zenoh=ZenohConfig(listen=[endpoint]), log_updates=False),
                             learner=learner, session=session)
        summary = second.run(timeout_s=300.0, local_workers=workers)
        second.close()
        session.close()
        return dict(env_steps_before_drop=before, env_steps=summary["env_steps"], reached_budget=learner.done,
                    workers_after=sum(r["alive"] for r in summary["workers"].values()),
                    chunks_after=sum(r["chunks"] for r in summary["workers"].values()))
    finally:
        stop_processes(workers)


def _tls_without_certificate(endpoint: str, lab: Path):
    """A TLS peer that trusts the lab's CA (it can check the learner) but shows no certificate of
    its own: mutual TLS must refuse it."""
    import json

    import zenoh

    from ms_rcgrasp import certs

    config = zenoh.Config()
    for key, value in (("mode", "peer"), ("scouting/multicast/enabled", False), ("connect/endpoints", [endpoint]),
                       ("listen/endpoints", []), ("transport/link/protocols", ["tls"]),
                       ("transport/link/tls", {"root_ca_certificate": str(lab / certs.CA_CERT)})):
        config.insert_json5(key, json.dumps(value))
    return zenoh.open(config)


def rogue_drill(work: Path) -> dict:
    """Each rogue's puts on the run's keys must reach neither the learner nor a worker."""
    from ms_rcgrasp import certs
    from ms_rcgrasp.transport import TLSConfig, ZenohConfig, free_loopback_endpoint, open_session

    lab, stranger_lab = work / "lab", work / "stranger"
    certs.init_ca(lab)
    certs.init_ca(stranger_lab)
    for role, name in (("learner", "main"), ("worker", "w1"), ("worker", "w2")):
        certs.issue(lab, role, name)
    certs.issue(stranger_lab, "worker", "w1")
    endpoint = free_loopback_endpoint().replace("tcp/", "tls/")
    learner = open_session(ZenohConfig(listen=[endpoint], tls=TLSConfig(str(lab), "learner")))
    worker = open_session(ZenohConfig(connect=[endpoint], tls=TLSConfig(str(lab), "worker", "w1")))
    received: list[bytes] = []
    subs = [s.declare_subscriber(key, lambda sample: received.append(sample.payload.to_bytes()))
            for s, key in ((learner, "rcgrasp/run/trajectory/*/*"), (worker, "rcgrasp/run/control"),
                           (worker, "rcgrasp/run/weights/*"))]
    attempts, refused = [], 0
    rogues = [("no certificate (plain tcp)", lambda: open_session(ZenohConfig(connect=[endpoint.replace("tls/", "tcp/")]))),
              ("TLS without a client certificate", lambda: _tls_without_certificate(endpoint, lab)),
              ("another CA", lambda: open_session(ZenohConfig(connect=[endpoint], tls=TLSConfig(str(stranger_lab), "worker", "w1")))),
              ("a worker certificate on the learner's keys",
               lambda: open_session(ZenohConfig(connect=[endpoint], tls=TLSConfig(str(lab), "worker", "w2")))),
              ("a worker certificate posing as another worker",
               lambda: open_session(ZenohConfig(connect=[endpoint], tls=TLSConfig(str(lab), "worker", "w2"))))]
    try:
        time.sleep(2.0)
        for name, connect in rogues:
            received.clear()
            try:
                rogue = connect()
            except Exception as exc:  # a session that cannot even open is refused too
                attempts.append(dict(rogue=name, refused=True, how=f"no session: {type(exc).__name__}"))
                refused += 1
                continue
            time.sleep(1.5)
            keys = (["rcgrasp/run/trajectory/w1/w1"] if "posing" in name else  # w2's name is its only key
                    ["rcgrasp/run/control", "rcgrasp/run/weights/1"] + (
                        [] if "learner's keys" in name else ["rcgrasp/run/trajectory/w1/w1"]))
            for key in keys:
                rogue.put(key, b"rogue")
            time.sleep(1.5)
            ok = b"rogue" not in received
            attempts.append(dict(rogue=name, keys=keys, refused=ok))
            refused += ok
            rogue.close()
    finally:
        del subs
        worker.close()
        learner.close()
    return dict(rogue_attempts=len(rogues), rogue_refused=refused, attempts=attempts)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--kills", type=int, default=10)
    parser.add_argument("--fuzz", type=int, default=2000, help="inputs per decoder")
    parser.add_argument("--demos", type=Path, help="a demo set (default: record two)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="no kill drill, a small corpus (tests)")
    parser.add_argument("--out", type=Path, default=RESULT)
    args = parser.parse_args()
    rng = random.Random(args.seed)
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        demos = args.demos
        if demos is None:
            from ms_rcgrasp.teleop.record import record_demos
            from ms_rcgrasp.transport import free_loopback_endpoint

            demos = work / "demos"
            record_demos(demos, episodes=2, seed=5, endpoint=free_loopback_endpoint(), session="faults")
        result: dict = {}
        print("fuzz corpus ...", flush=True)
        result.update(fuzz_corpus(200 if args.quick else args.fuzz, demos, np.random.default_rng(args.seed)))
        print("hostile chunks through the learner ...", flush=True)
        result.update(learner_drill(100 if args.quick else 1000, np.random.default_rng(args.seed)))
        print("rogue peers ...", flush=True)
        result.update(rogue_drill(work))
        if not args.quick:
            print("a dropped learner session ...", flush=True)
            result["session_drop"] = session_drill()
            print(f"kills: {args.kills} SIGKILLs across the smoke curriculum ...", flush=True)
            drill = kill_drill(demos, args.kills, work, rng)
            result.update(drill)
        result["learner_crashes"] = 0 if result.get("finished", True) else 1
        drop = result.get("session_drop")  # both of its workers must outlive the drop
        result["worker_crashes"] = 0 if drop is None else 2 - drop["workers_after"]
    print(json.dumps(result, indent=1))
    write_results(args.out, result)


if __name__ == "__main__":
    shutil.which("pgrep") or sys.exit("faults.py needs pgrep (procps)")
    main()
