"""TLS runs: the lab's certificates, the refusal to listen openly, and real Zenoh sessions on
loopback where only the lab's peers join and each role may only do its own part."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from ms_rcgrasp import certs
from ms_rcgrasp.messages import TrajectoryChunk
from ms_rcgrasp.rl.config import EnvConfig, PPOConfig, TrainConfig
from ms_rcgrasp.rl.policy import PolicyConfig
from ms_rcgrasp.transport import RunSecurity, TLSConfig, ZenohConfig, open_session
from ms_rcgrasp.teleop.record import record_demos
from orchestrator.reporting import read_rows
from workers.launcher import LocalCluster, train_distributed

from .chunks import zero_arrays
from .net import free_endpoint


@pytest.mark.parametrize("endpoint", ["tcp/0.0.0.0:7447", "tcp/192.168.1.20:7447"])
def test_listening_beyond_loopback_without_tls_is_refused_unless_asked_for(endpoint):
    with pytest.raises(ValueError, match=r"without TLS.*--tls DIR.*--insecure"):
        ZenohConfig(listen=[endpoint]).to_zenoh()
    ZenohConfig(listen=[endpoint], insecure=True).to_zenoh()  # the explicit opt-out
    ZenohConfig(listen=["tcp/127.0.0.1:7447"]).to_zenoh()  # loopback stays the zero-set-up default


def _session(lab, role, name, listen=(), connect=()):
    return open_session(ZenohConfig(listen=list(listen), connect=list(connect), tls=TLSConfig(str(lab), role, name)))


def _collect(session, key, into: list):
    return session.declare_subscriber(key, lambda sample: into.append(sample.payload.to_bytes()))


def _await_routes(*routes: tuple, timeout_s: float = 30.0) -> None:
    """Wait until each allowed (session, key) put has a subscriber to reach: a put made before the
    TLS peers have connected and exchanged declarations is lost, which a fixed sleep only makes
    unlikely on a loaded machine. Refused puts have no route to wait for; they are made after."""
    publishers = [(session.declare_publisher(key), key) for session, key in routes]
    deadline = time.monotonic() + timeout_s
    for publisher, key in publishers:
        while not publisher.matching_status.matching:
            assert time.monotonic() < deadline, f"no subscriber for {key} after {timeout_s} s: the peers never connected"
            time.sleep(0.05)
        publisher.undeclare()


@pytest.mark.slow
def test_only_the_labs_peers_join_and_each_role_only_does_its_own_part(lab, tmp_path):
    endpoint = free_endpoint()
    learner = _session(lab, "learner", "main", listen=[endpoint])
    worker, other_worker = (_session(lab, "worker", n, connect=[endpoint]) for n in ("a", "b"))
    stranger_lab = tmp_path / "stranger"
    certs.init_ca(stranger_lab)
    certs.issue(stranger_lab, "worker", "a")
    stranger = open_session(ZenohConfig(connect=[endpoint], tls=TLSConfig(str(stranger_lab), "worker", "a")))
    plain = open_session(ZenohConfig(connect=[endpoint]))  # no TLS at all
    sessions = [learner, worker, other_worker, stranger, plain]
    try:
        trajectories, controls, weights, stranger_weights = [], [], [], []
        subs = [_collect(learner, "rcgrasp/run/trajectory/*/*", trajectories), _collect(other_worker, "rcgrasp/run/control", controls),
                _collect(worker, "rcgrasp/run/weights/*", weights), _collect(stranger, "rcgrasp/run/weights/*", stranger_weights)]
        learner.declare_queryable("rcgrasp/run/config", lambda q: q.reply("rcgrasp/run/config", b"the run config"))
        _await_routes((worker, "rcgrasp/run/trajectory/a/w1"), (learner, "rcgrasp/run/control"),
                      (learner, "rcgrasp/run/weights/1"))
        worker.put("rcgrasp/run/trajectory/a/w1", b"chunk")
        worker.put("rcgrasp/run/trajectory/b/w1", b"a chunk under the other worker's name")  # refused
        worker.put("rcgrasp/run/control", b"stop from a worker")  # a learner's key: no peer accepts it
        stranger.put("rcgrasp/run/trajectory/a/w1", b"stranger chunk")
        plain.put("rcgrasp/run/trajectory/local/w1", b"plain chunk")
        learner.put("rcgrasp/run/control", b"stop from the learner")
        learner.put("rcgrasp/run/weights/1", b"weights")
        time.sleep(1.5)
        answers = [r.ok.payload.to_bytes() for r in worker.get("rcgrasp/run/config", timeout=3) if r.ok is not None]
        assert trajectories == [b"chunk"]  # not under another certificate's name, nor the stranger's or plain peer's
        assert controls == [b"stop from the learner"]
        assert weights == [b"weights"] and stranger_weights == []
        assert answers == [b"the run config"]
        del subs
    finally:
        for session in sessions:
            session.close()


def _one_of_each(lab: Path, folder: Path, *identities: str) -> str:
    """A lab folder holding the CA and only the named certificates (`role.name`), so that each
    role's certificate is the only one and needs no `--tls-name`."""
    folder.mkdir()
    for name in ("ca.pem", "ca.key", "issued.json", *(f"{i}.{ext}" for i in identities for ext in ("pem", "key"))):
        (folder / name).write_bytes((lab / name).read_bytes())
    return str(folder)


def _tiny_config() -> TrainConfig:
    return TrainConfig(env=EnvConfig(env_id="RCGrasp-FaceGraspDirection-v1", kwargs={"step_limit": 20}),
                       policy=PolicyConfig(hidden=16, layers=1), policy_variant="pose63", chunk_steps=16,
                       batch_chunks=2, ppo=PPOConfig(minibatches=1, epochs=1), total_env_steps=96)


@pytest.mark.slow
def test_a_tls_run_of_a_learner_and_two_workers_learns(lab, tmp_path):
    one = _one_of_each(lab, tmp_path / "one", "learner.main", "worker.a")
    summary = train_distributed(_tiny_config(), workers=2, run="tlsrun", listen=free_endpoint(), timeout_s=240,
                                security=RunSecurity(tls=one))
    assert summary["env_steps"] >= 96 and summary["updates"] >= 3
    # every chunk came over TLS from the local workers (the second may join after a tiny budget is spent)
    assert 1 <= len(summary["workers"]) <= 2 and summary["rejected"] == {}


def _hostile_chunks(config: TrainConfig, worker_id: str) -> list[tuple[str, TrajectoryChunk]]:
    """Issue 30's attacks, each a chunk a worker certificate can put on its own key."""
    t, p = config.chunk_steps, config.policy
    honest = zero_arrays(config)
    honest["episode_starts"][0] = True

    def chunk(stats=(), claimed=worker_id, **arrays):
        return TrajectoryChunk(claimed, 0, 1, {**honest, **arrays}, episode_stats=list(stats))

    nan_rewards = np.zeros(t, np.float32)
    nan_rewards[3] = np.nan
    return [("float64", chunk(obs=np.zeros((t, p.obs_dim), np.float64))),
            ("shape", chunk(obs=np.zeros((t, p.obs_dim - 1), np.float32))),
            ("nan rewards", chunk(rewards=nan_rewards)),
            ("forged stats", chunk([{"return": 9999.5, "length": 100, "success": True}] * 40)),
            ("forged id", chunk(claimed="worker-0"))]


@pytest.mark.slow
def test_a_worker_certificate_cannot_crash_or_steer_a_tls_run(lab, tmp_path):
    """A process holding the valid worker certificate `b` sends every attack of issue 30 into a TLS
    run learning from worker `a`: each is a counted rejection, the run reaches its budget, and none
    of the forged numbers reaches what the learner booked."""
    from ms_rcgrasp.messages import encode
    from workers.topics import trajectory_key

    config = replace(_tiny_config(), total_env_steps=192)
    folder = _one_of_each(lab, tmp_path / "lab", "learner.main", "worker.a", "worker.b")
    endpoint = free_endpoint()
    attacker = open_session(ZenohConfig(connect=[endpoint], tls=TLSConfig(folder, "worker", "b")))
    sent, returns = [], []

    def attack(task, stats):
        returns.append(stats.get("episode/return", 0.0))
        if not sent:  # once the run is under way: the honest worker's first batch was learned
            for name, chunk in _hostile_chunks(config, "rogue"):
                attacker.put(trajectory_key("attacked", "b", "rogue"), encode(chunk))
                sent.append(name)

    try:
        summary = train_distributed(config, workers=1, run="attacked", listen=endpoint, timeout_s=300, on_update=attack,
                                    security=RunSecurity(tls=folder, worker_name="a"))
    finally:
        attacker.close()
    assert len(sent) == 5 and summary["env_steps"] >= 192 and summary["updates"] >= 3
    # the decoder refuses what breaks the format (NaN), the learner's checks what breaks the run (dtype, shape)
    refused = " | ".join(f"{reason} x{n}" for reason, n in {**summary["dropped"], **summary["rejected"]}.items())
    assert "float64" in refused and "shape (16, 62)" in refused and "'rewards' must be 1-d and finite" in refused, refused
    assert summary["rejected"].get("worker id not its key's") == 1, summary["rejected"]
    assert sum(summary["rejected_episodes"].values()) >= 40, "every forged episode statistic refused"
    assert summary["workers"]["b/rogue"]["chunks"] <= 1, "at most the honest-arrays chunk of the forged stats"
    assert returns and max(returns) < 100, "no forged return (9999.5) reached the learner's statistics"


@pytest.mark.slow
def test_the_benchmarks_cluster_runs_over_tls_with_a_named_worker_certificate(lab, tmp_path):
    """`benchmarks/pipeline.py --tls DIR` (and sample_efficiency's reference) run this cluster."""
    with LocalCluster(_tiny_config(), workers=1, run="benchtls", endpoint=free_endpoint(), out=tmp_path,
                      security=RunSecurity(tls=str(lab), worker_name="b")) as cluster:
        assert cluster.wait(timeout_s=240) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["env_steps"] >= 96 and summary["rejected"] == {}


@pytest.mark.slow
def test_demos_record_over_tls_as_the_teleop_and_operator_certificates(lab, tmp_path):
    """`rcgrasp demos record --tls DIR` and `benchmarks/teleop.py --tls DIR`."""
    folder = _one_of_each(lab, tmp_path / "robotlab", "teleop.robot", "operator.quest")
    summary = record_demos(tmp_path / "demos", episodes=1, endpoint=free_endpoint(), tls=folder)
    assert summary["successful"] == 1
    with pytest.raises(ValueError, match="2 operator certificates"):  # the full lab: which operator is ambiguous
        record_demos(tmp_path / "more", episodes=1, endpoint=free_endpoint(), tls=str(lab))


@pytest.mark.slow
def test_the_operator_drives_the_teleop_client_and_nothing_else(lab):
    endpoint = free_endpoint()
    robot = _session(lab, "teleop", "robot", listen=[endpoint])
    operator, watcher = (_session(lab, "operator", n, connect=[endpoint]) for n in ("quest", "watch"))
    worker = _session(lab, "worker", "a", connect=[endpoint])
    try:
        targets, states = [], []
        subs = [_collect(robot, "rcgrasp/teleop/s/target", targets), _collect(watcher, "rcgrasp/teleop/s/state", states)]
        _await_routes((operator, "rcgrasp/teleop/s/target"), (robot, "rcgrasp/teleop/s/state"))
        operator.put("rcgrasp/teleop/s/target", b"pose")
        worker.put("rcgrasp/teleop/s/target", b"a worker steering the robot")
        operator.put("rcgrasp/teleop/s/state", b"an operator faking the robot's state")
        robot.put("rcgrasp/teleop/s/state", b"state")
        time.sleep(1.5)
        assert targets == [b"pose"] and states == [b"state"]
        del subs
    finally:
        for session in (robot, operator, watcher, worker):
            session.close()


def test_a_tls_sessions_endpoints_are_named_as_it_opens_them(lab):
    """The learner's start line names what it listens on: with --tls a tcp/ endpoint is tls/."""
    config = ZenohConfig(listen=["tcp/127.0.0.1:7447"], connect=["tcp/10.0.0.5:7447"], tls=TLSConfig(str(lab), "learner", "main"))
    assert config.endpoints() == (["tls/127.0.0.1:7447"], ["tls/10.0.0.5:7447"])
    assert ZenohConfig(listen=["tcp/127.0.0.1:7447"]).endpoints() == (["tcp/127.0.0.1:7447"], [])


def _consistent_success(config: TrainConfig, task: int) -> TrajectoryChunk:
    """One whole episode that ends in a success, its statistics exactly what its arrays hold: no
    check the learner can make tells it from a real one, so only where switches look can keep it out."""
    arrays = zero_arrays(config)
    t = config.chunk_steps
    arrays["episode_starts"][0] = arrays["terminated"][-1] = arrays["success"][-1] = True
    arrays["rewards"][:] = 0.5
    return TrajectoryChunk("rogue", 0, task, arrays, episode_stats=[{"return": 0.5 * t, "length": t, "success": True}])


@pytest.mark.slow
def test_a_worker_certificate_reporting_successes_does_not_steer_an_orchestrated_tls_run(lab, tmp_path, recorded_demos):
    """`rcgrasp train --tls` with evaluation-switched stages (the quick preset's rule) on the smoke
    preset's budgets, while worker certificate `b` floods every task with successful episodes
    that pass every check: the forged episodes fill the training window, yet every stage switch and
    every schedule fired on the orchestrator's own evaluations or on budgets, in the stages' order."""
    import threading

    from ms_rcgrasp.messages import encode
    from orchestrator.config import OrchestratorConfig
    from workers.topics import trajectory_key

    data = json.loads(OrchestratorConfig.preset_config("smoke").to_json())
    for plan in data["tasks"]:  # thresholds an honest 1-episode evaluation rarely reaches, a flood always would
        plan.update(switch_on="evaluation", gail_success=0.99, rl_success=0.99, plateau_tolerance=100.0,
                    gail_max_env_steps=256, rl_max_env_steps=256)
    data.update(progress={"every": 256, "episodes": 1}, eval_before_whole_episodes=0)
    config_path = tmp_path / "config.json"
    config_path.write_text(json.dumps(data))
    train = OrchestratorConfig.from_dict(data).train
    folder = _one_of_each(lab, tmp_path / "lab", "learner.main", "worker.a", "worker.b")
    endpoint, run_dir = free_endpoint(), tmp_path / "run"
    stop, sent = threading.Event(), [0]

    def flood():
        attacker = open_session(ZenohConfig(connect=[endpoint], tls=TLSConfig(folder, "worker", "b")))
        try:
            while not stop.wait(0.05):
                for task in (1, 2, 3):
                    attacker.put(trajectory_key("orchestrator", "b", "rogue"), encode(_consistent_success(train, task)))
                    sent[0] += 1
        finally:
            attacker.close()

    thread = threading.Thread(target=flood, daemon=True)
    thread.start()
    try:
        proc = subprocess.run([sys.executable, "-m", "orchestrator", "train", "--config", str(config_path), "--run-dir",
                               str(run_dir), "--demos", str(recorded_demos[0]), "--tls", folder, "--tls-worker", "a",
                               "--listen", endpoint], capture_output=True, text=True, timeout=900)
    finally:
        stop.set()
        thread.join(timeout=30)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-3000:]
    assert sent[0] > 100
    rows = read_rows(run_dir / "metrics.csv")
    assert max(float(r["success_rate"] or 0) for r in rows if r["phase"] == "task1") > 0.5, "the flood was booked"
    switches = [json.loads(line) for line in (run_dir / "switches.jsonl").read_text().splitlines()]
    for task in (1, 2, 3):
        assert [(s["source"], s["target"]) for s in switches if s["task"] == task] == [
            ("gail", "gail+rl"), ("gail+rl", "rl+step"), ("rl+step", "done")]
    state = torch.load(run_dir / "checkpoint.pt", weights_only=True)["state"]
    evaluated = {(p["task"], p["task_steps"], p["success_rate"]) for p in state["progress"]}
    for s in switches:
        assert s["metric"] in ("stage budget", "budget", "plateau", "evaluation"), s
        if s["metric"] == "evaluation":
            assert (s["task"], s["task_steps"], s["value"]) in evaluated, s
    hardened = [n for n in state["notes"] if "first_success schedule" in n]
    honest_successes = {p["task_steps"] for p in state["progress"] if p["task"] == 2 and p["success_rate"] > 0}
    assert all(int(n.split(" at ")[1].split(" steps")[0]) in honest_successes for n in hardened), hardened
