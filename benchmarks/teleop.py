"""Teleop loop rate and operator-pose-to-action latency with recording on, against the bare env.

Three figures from one run, on one machine:
- the bare `RCGrasp-Grasp-v1` step rate (IK expert actions, no Zenoh, no recording): the ceiling;
- real time: the client paced at the env's control frequency (20 Hz), fed by a VR-like operator
  thread that publishes the scripted operator's pose at 90 Hz over Zenoh on loopback; we report
  the loop rate held and the age of the newest pose when each action is computed (p50, p99); the
  operator runs in its own process, as a device would;
- lockstep: the client as fast as the operator answers (how demo sets get recorded).

    python benchmarks/teleop.py [--seconds 15] [--tls DIR]     (or: rcgrasp bench teleop)

With `--tls DIR` (a lab folder from `rcgrasp certs`) the client and the operator join as their
roles' certificates over TLS with access control, as on a robot PC: the figures then include it.

writes benchmarks/results/teleop.json (keys loop_hz, control_hz, latency_p50_ms, latency_p99_ms).
"""

from __future__ import annotations

import argparse
import json
import logging
import platform
import tempfile
import multiprocessing as mp
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import ms_rcgrasp  # noqa: F401
from ms_rcgrasp.scripted import IKExpert
from ms_rcgrasp.teleop.client import TeleopClient, TeleopConfig
from ms_rcgrasp.teleop.demos import record_demos
from ms_rcgrasp.teleop.operator import ScriptedOperator
from ms_rcgrasp.teleop.protocol import decode_state, encode, state_key, target_key
from ms_rcgrasp.transport import TLSConfig, ZenohConfig, open_session

RESULT = Path(__file__).resolve().parent / "results" / "teleop.json"


def bare_env_rate(steps: int) -> float:
    env = gym.make("RCGrasp-Grasp-v1", obs_mode="state", control_mode="pd_joint_vel", render_backend="cpu")
    env.reset(seed=0)
    expert, task, t0 = IKExpert(env), 1, time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(expert.act(task))
        task = int(info["next_task"][0])
        if terminated[0] or truncated[0]:
            env.reset()
            task = 1
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


def vr_like_operator(endpoint: str, session: str, rate_hz: float, stop, tls: str | None) -> None:
    """Publishes the scripted operator's current pose at `rate_hz`, like a tracked controller."""
    zenoh = open_session(ZenohConfig(connect=[endpoint], tls=TLSConfig(tls, "operator") if tls else None))
    pub, sub = zenoh.declare_publisher(target_key(session)), zenoh.declare_subscriber(state_key(session))
    operator, state, seq = ScriptedOperator(seed=0), None, 0
    while not stop.is_set():
        while (sample := sub.try_recv()) is not None:
            state = decode_state(sample.payload.to_bytes())
        if state is not None:
            seq += 1
            pub.put(encode(operator.target(state, seq, "vr-like")))
        time.sleep(1.0 / rate_hz)
    zenoh.close()


def real_time(seconds: float, endpoint: str, pointcloud_every: int, tls: str | None = None) -> dict:
    with tempfile.TemporaryDirectory() as out:
        zenoh = ZenohConfig(listen=[endpoint], tls=TLSConfig(tls, "teleop") if tls else None)
        client = TeleopClient(TeleopConfig(session="bench", out=Path(out), zenoh=zenoh,
                                           pointcloud_every=pointcloud_every))
        stop = mp.get_context("spawn").Event()
        operator = mp.get_context("spawn").Process(target=vr_like_operator, args=(endpoint, "bench", 90.0, stop, tls),
                                                   daemon=True)
        operator.start()
        steps, t0, deadline = 0, None, time.monotonic() + seconds + 5.0
        period = client.raw.control_timestep
        next_tick = time.monotonic()
        try:
            while time.monotonic() < deadline:
                was_running = client.status == "running"
                client.serve_one()
                if was_running:
                    steps += 1
                    t0 = t0 or time.monotonic()
                next_tick = max(next_tick + period, time.monotonic() - period)
                time.sleep(max(0.0, next_tick - time.monotonic()))
            elapsed = time.monotonic() - t0
        finally:
            stop.set()
            operator.join(timeout=5)
            client.close()
    latency = np.asarray(client.latencies[5:]) * 1000
    return dict(loop_hz=steps / elapsed, control_hz=1.0 / period, latency_p50_ms=float(np.percentile(latency, 50)),
                latency_p99_ms=float(np.percentile(latency, 99)), samples=len(latency), episodes=len(client.finished))


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=15.0, help="real-time run length")
    parser.add_argument("--lockstep-episodes", type=int, default=3)
    parser.add_argument("--endpoint", default="tcp/127.0.0.1:17447")
    parser.add_argument("--pointcloud-every", type=int, default=TeleopConfig.pointcloud_every,
                        help="record a point cloud every N steps in the real-time run (0: none)")
    parser.add_argument("--out", type=Path, default=RESULT)
    parser.add_argument("--tls", metavar="DIR", help="client and operator join with TLS as the teleop and operator "
                                                     "certificates of the lab folder DIR")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)

    bare = bare_env_rate(600)
    print(f"bare env (IK expert, no Zenoh, no recording): {bare:.1f} steps/s")
    rt = real_time(args.seconds, args.endpoint, args.pointcloud_every, args.tls)
    print(f"real time: {rt['loop_hz']:.2f} Hz held of {rt['control_hz']:.0f} Hz; pose-to-action latency "
          f"p50 {rt['latency_p50_ms']:.1f} ms, p99 {rt['latency_p99_ms']:.1f} ms ({rt['samples']} actions)")
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        summary = record_demos(out, episodes=args.lockstep_episodes, endpoint=args.endpoint.replace("17447", "17448"),
                               tls=args.tls)
        total_steps = summary["mean_episode_steps"] * summary["successful"]
        lockstep_hz = total_steps / (time.perf_counter() - t0)
    print(f"lockstep with the scripted operator process (incl. start-up): {lockstep_hz:.1f} steps/s "
          f"= {lockstep_hz / bare:.2f}x the bare env")
    result = dict(**rt, bare_env_steps_per_s=bare, lockstep_steps_per_s=lockstep_hz,
                  lockstep_ratio_vs_bare=lockstep_hz / bare, period_ms=1000 / rt["control_hz"],
                  pointcloud_every=args.pointcloud_every, tls=bool(args.tls),
                  machine=dict(platform=platform.platform()))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    return result


if __name__ == "__main__":
    main()
