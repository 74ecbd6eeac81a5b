"""Teleop loop rate and operator-pose-to-action latency with recording on, against the bare env.

Four figures from one run, on one machine:
- the bare `RCGrasp-Grasp-v1` step rate (IK expert actions, no Zenoh, no recording): the ceiling;
- real time: the client paced at the env's control frequency (20 Hz), fed by a VR-like operator
  thread that publishes the scripted operator's pose at 90 Hz over Zenoh on loopback; we report
  the loop rate held and the age of the newest pose when each action is computed (p50, p99); the
  operator runs in its own process, as a device would;
- the browser row: the same real-time client fed by the operator page (`rcgrasp operator-web`) in
  Debian's headless chromium, synthetic mode, sending at 90 Hz: the age of the page's newest target
  (browser clock) when each action is computed, through the WebSocket, the bridge and Zenoh;
- lockstep: the client as fast as the operator answers (how demo sets get recorded).

    python benchmarks/teleop.py [--seconds 15] [--tls DIR]     (or: rcgrasp bench teleop)

With `--tls DIR` (a lab folder from `rcgrasp certs`) the client and the operator join as their
roles' certificates over TLS with access control, as on a robot PC: the figures then include it.

writes benchmarks/results/teleop.json (keys loop_hz, control_hz, latency_p50_ms, latency_p99_ms,
browser).
"""

from __future__ import annotations

import argparse
import logging
import multiprocessing as mp
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import gymnasium as gym
import numpy as np

import ms_rcgrasp  # noqa: F401
from ms_rcgrasp.scripted import IKExpert
from ms_rcgrasp.results import write_results
from ms_rcgrasp.teleop.client import TeleopClient
from ms_rcgrasp.teleop.config import TeleopConfig
from ms_rcgrasp.teleop.record import record_demos
from ms_rcgrasp.teleop.operator import ScriptedOperator
from ms_rcgrasp.teleop.protocol import decode_state, encode, state_key, target_key
from ms_rcgrasp.transport import TLSConfig, ZenohConfig, free_loopback_endpoint, open_session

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


@contextmanager
def vr_like(endpoint: str, tls: str | None, work: Path):
    stop = mp.get_context("spawn").Event()
    operator = mp.get_context("spawn").Process(target=vr_like_operator, args=(endpoint, "bench", 90.0, stop, tls),
                                               daemon=True)
    operator.start()
    try:
        yield
    finally:
        stop.set()
        operator.join(timeout=5)


@contextmanager
def browser_page(endpoint: str, tls: str | None, work: Path):
    """The operator page in Debian's headless chromium (synthetic mode, sending at 90 Hz like a
    headset's frame loop) through `rcgrasp operator-web`: browser clock to action, bridge included."""
    from playwright.sync_api import sync_playwright

    port = free_loopback_endpoint().rsplit(":", 1)[1]
    command = [sys.executable, "-m", "orchestrator", "operator-web", "--session", "bench", "--connect", endpoint,
               "--listen", f"127.0.0.1:{port}", "--cert-dir", str(work / "cert"), *(["--tls", tls] if tls else [])]
    bridge = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        url = next(m.group(1) for line in bridge.stdout if (m := re.search(r"(https://\S+)", line)))
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=shutil.which("chromium") or "/usr/bin/chromium",
                                        args=["--no-sandbox", "--enable-unsafe-swiftshader"])
            page = browser.new_context(ignore_https_errors=True).new_page()
            page.goto(url + "&synthetic=1&hz=90")
            yield
            browser.close()
    finally:
        bridge.terminate()
        bridge.wait(timeout=20)


def real_time(seconds: float, endpoint: str, pointcloud_every: int, tls: str | None = None, operator=vr_like) -> dict:
    with tempfile.TemporaryDirectory() as out:
        zenoh = ZenohConfig(listen=[endpoint], tls=TLSConfig(tls, "teleop") if tls else None)
        client = TeleopClient(TeleopConfig(session="bench", out=Path(out), zenoh=zenoh,
                                           pointcloud_every=pointcloud_every))
        with operator(endpoint, tls, Path(out)):
            return _serve(client, seconds)


def _serve(client: TeleopClient, seconds: float) -> dict:
    """The client at its control rate for `seconds` of running episodes (after the operator's first start)."""
    steps, t0, deadline = 0, None, None
    period = client.raw.control_timestep
    next_tick, give_up = time.monotonic(), time.monotonic() + 180.0  # a page's browser starts in seconds
    try:
        while deadline is None or time.monotonic() < deadline:
            if t0 is None and time.monotonic() > give_up:
                raise RuntimeError("the operator never started an episode")
            was_running = client.status == "running"
            client.serve_one()
            if was_running:
                steps += 1
                if t0 is None:
                    t0, deadline = time.monotonic(), time.monotonic() + seconds
            next_tick = max(next_tick + period, time.monotonic() - period)
            time.sleep(max(0.0, next_tick - time.monotonic()))
        elapsed = time.monotonic() - t0
    finally:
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
    parser.add_argument("--quick", action="store_true", help="3 s real-time runs and one lockstep episode (tests)")
    args = parser.parse_args(argv)
    if args.quick:
        args.seconds, args.lockstep_episodes = 3.0, 1
    logging.basicConfig(level=logging.WARNING)

    bare = bare_env_rate(600)
    print(f"bare env (IK expert, no Zenoh, no recording): {bare:.1f} steps/s")
    rt = real_time(args.seconds, args.endpoint, args.pointcloud_every, args.tls)
    print(f"real time: {rt['loop_hz']:.2f} Hz held of {rt['control_hz']:.0f} Hz; pose-to-action latency "
          f"p50 {rt['latency_p50_ms']:.1f} ms, p99 {rt['latency_p99_ms']:.1f} ms ({rt['samples']} actions)")
    browser = real_time(args.seconds, free_loopback_endpoint(), args.pointcloud_every, args.tls,
                        operator=browser_page)
    print(f"browser page through the bridge: {browser['loop_hz']:.2f} Hz held; browser-target-to-action latency "
          f"p50 {browser['latency_p50_ms']:.1f} ms, p99 {browser['latency_p99_ms']:.1f} ms ({browser['samples']} actions)")
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        summary = record_demos(out, episodes=args.lockstep_episodes, endpoint=free_loopback_endpoint(),
                               tls=args.tls)
        total_steps = summary["mean_episode_steps"] * summary["successful"]
        lockstep_hz = total_steps / (time.perf_counter() - t0)
    print(f"lockstep with the scripted operator process (incl. start-up): {lockstep_hz:.1f} steps/s "
          f"= {lockstep_hz / bare:.2f}x the bare env")
    result = dict(**rt, browser={k: browser[k] for k in ("loop_hz", "latency_p50_ms", "latency_p99_ms", "samples")},
                  bare_env_steps_per_s=bare, lockstep_steps_per_s=lockstep_hz,
                  lockstep_ratio_vs_bare=lockstep_hz / bare, period_ms=1000 / rt["control_hz"],
                  pointcloud_every=args.pointcloud_every, tls=bool(args.tls),
                  machine=dict(platform=platform.platform()))
    write_results(args.out, result)
    return result


if __name__ == "__main__":
    main()
