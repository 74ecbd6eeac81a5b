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
   each; any outcome other than a valid result or the documented error counts as a crash.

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
