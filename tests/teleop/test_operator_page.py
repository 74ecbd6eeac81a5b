"""The operator page in a real browser (Debian's chromium, headless, driven by Playwright): the
teleop client, the bridge and the page in synthetic mode record an episode from the page's targets.

A second test drives the XR mode through Meta's WebXR emulator (iwer, `?emulate=quest3`): an
emulated Quest 3 controller calibrates, starts an episode, moves the target, grips, and re-grips
with the clutch. What only a physical headset checks: its browser, tracking and comfort.
Set RCGRASP_SCREENSHOTS=DIR to keep the page's screenshot (the README's comes from here).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
from playwright.sync_api import sync_playwright

from ms_rcgrasp.demos.dataset import DemoSet

from ..net import free_endpoint

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
pytestmark = pytest.mark.slow


def _cli(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "orchestrator", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def _page_url(bridge: subprocess.Popen) -> str:
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = bridge.stdout.readline()
        if match := re.search(r"(https://\S+)", line):
            return match.group(1)
        assert bridge.poll() is None, "the bridge exited: " + line + bridge.stdout.read()
    raise AssertionError("the bridge printed no URL")


def _text(page, element: str) -> str:
    return page.locator(f"#{element}").inner_text()


@pytest.fixture
def browser():
    assert Path(CHROMIUM).exists(), "chromium is missing: scripts/bootstrap.sh installs Debian's package"
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--enable-unsafe-swiftshader"])
        yield browser.new_context(ignore_https_errors=True, viewport={"width": 1280, "height": 800})
        browser.close()


@contextmanager
def _robot_and_bridge(tmp_path: Path, *teleop_args: str):
    """`rcgrasp teleop` and `rcgrasp operator-web` on loopback; yields the page URL and the client."""
    endpoint, port = free_endpoint(), free_endpoint().rsplit(":", 1)[1]
    teleop = _cli("teleop", "--session", "page", "--listen", endpoint, "--out", str(tmp_path / "demos"),
                  "--operator-id", "web", *teleop_args)
    bridge = _cli("operator-web", "--session", "page", "--connect", endpoint, "--listen", f"127.0.0.1:{port}",
                  "--cert-dir", str(tmp_path / "cert"))
    try:
        yield _page_url(bridge), teleop
    finally:
        for process in (teleop, bridge):
            process.terminate()
            process.wait(timeout=20)


def test_the_page_records_an_episode_through_the_bridge(browser, tmp_path):
    # lockstep: the env steps on the page's answers, so a loaded machine (chromium's software WebGL
    # beside the sim on 2 cores) slows the episode instead of timing it out before the grasp
    with _robot_and_bridge(tmp_path, "--episodes", "1", "--lockstep") as (url, teleop):
        refused = browser.new_page()
        refused.goto(re.sub(r"token=\S+", "token=wrong", url))
        refused.wait_for_function("document.getElementById('connection').textContent.includes('refused')")
        refused.close()
        page = browser.new_page()
        failed = []
        page.on("response", lambda r: failed.append(f"{r.status} {r.url}") if r.status >= 400 else None)
        page.goto(url + "&synthetic=1")
        page.wait_for_function("window.rcgrasp && window.rcgrasp.state && window.rcgrasp.state.status === 'running'"
                               " && window.rcgrasp.state.task_index >= 1", timeout=180_000)
        # the robot is the URDF's, drawn where the arm is; the cup is its mesh; nothing failed to load
        page.wait_for_function("window.rcgrasp.robot.model !== null || window.rcgrasp.robot.error !== null")
        assert page.evaluate("window.rcgrasp.robot.error") is None and _text(page, "robot") == "URDF"
        assert page.evaluate(ROBOT_PIXELS) > 2000, "the arm's meshes cover the view where it stands"
        assert failed == [], failed
        open_gap = page.evaluate(FINGERS)
        # the HUD shows the state the page received
        state = page.evaluate("window.rcgrasp.state")
        assert _text(page, "task").startswith(str(state["task_index"])) and _text(page, "status") == state["status"]
        assert _text(page, "connection") == "connected" and len(state["link_points"]) >= 7
        # the recording HUD: the file being written, its number as the episode, time, saved set, link delay
        assert state["recording"]["file"] == "episode_0000.mcap" and "episode_0000.mcap" in _text(page, "recording")
        assert _text(page, "episode") == "0" and _text(page, "elapsed").endswith(" s")
        assert _text(page, "saved") == "0 successful of 0" and _text(page, "latency").endswith(" ms")
        assert re.fullmatch(r"\d+ Hz, \d+ ms old", _text(page, "rate")), _text(page, "rate")
        if os.environ.get("RCGRASP_SCREENSHOTS"):
            page.screenshot(path=str(Path(os.environ["RCGRASP_SCREENSHOTS"]) / "operator-page.png"))
        # the drawn fingers follow the gripper's joints as the synthetic operator closes the hand
        page.wait_for_function("window.rcgrasp.state.joint_positions[6] < 0.03", timeout=180_000)
        closed_gap = page.evaluate(FINGERS)
        assert abs((open_gap[0] - closed_gap[0]) - (open_gap[1] - closed_gap[1])) < 1e-3, (open_gap, closed_gap)
        assert open_gap[0] - closed_gap[0] > 0.01
        assert teleop.wait(timeout=180) == 0, teleop.stdout.read()
        page.wait_for_function("window.rcgrasp.state.status === 'success'", timeout=10_000)
        assert page.evaluate("window.rcgrasp.stats.rejected") == []
    summary = DemoSet(tmp_path / "demos").summary()
    assert summary["episodes"] == 1 and summary["successful"] == 1, summary


ROBOT_PIXELS = """() => {
  // pixels that change when the URDF robot is hidden: the arm is drawn, not just loaded
  const { renderer, scene, camera } = window.rcgrasp.three, model = window.rcgrasp.robot.model;
  const grab = (visible) => {
    model.visible = visible;
    renderer.render(scene, camera);
    const gl = renderer.getContext(), w = gl.drawingBufferWidth, h = gl.drawingBufferHeight;
    const pixels = new Uint8Array(w * h * 4);
    gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, pixels);
    return pixels;
  };
  const shown = grab(true), hidden = grab(false);
  model.visible = true;
  let changed = 0;
  for (let i = 0; i < shown.length; i += 4) if (Math.abs(shown[i] - hidden[i]) + Math.abs(shown[i + 1] - hidden[i + 1]) > 30) changed++;
  return changed;
}"""
FINGERS = "[window.rcgrasp.fingerGap(), window.rcgrasp.state.joint_positions[6] + window.rcgrasp.state.joint_positions[7]]"


def test_the_page_shows_a_refusal_and_survives_nested_json(browser, tmp_path):
    """Desktop mode: a target moved 0.3 m from the hand is refused by the client and the page says
    so with what to do; 5000-deep JSON sent over the page's socket gets `rejected` and the page
    stays connected and keeps receiving states."""
    with _robot_and_bridge(tmp_path) as (url, _):
        page = browser.new_page()
        page.goto(url)
        page.wait_for_function("window.rcgrasp && window.rcgrasp.state && window.rcgrasp.target.position",
                               timeout=180_000)  # the client imports ManiSkill and builds its scene first
        page.keyboard.press("Enter")
        page.wait_for_function("window.rcgrasp.state.status === 'running'", timeout=60_000)
        page.evaluate("window.rcgrasp.target.position.x += 0.3")
        page.wait_for_function("document.getElementById('rejected').textContent.includes('m from the hand')",
                               timeout=10_000)
        assert "bring" in _text(page, "rejected") and page.locator("#rejected").get_attribute("class") == "bad"
        states = page.evaluate("window.rcgrasp.stats.states")
        page.evaluate("window.rcgrasp.sendRaw('['.repeat(5000) + ']'.repeat(5000))")
        page.wait_for_function("window.rcgrasp.stats.rejected.length === 1")
        assert "nest" in page.evaluate("window.rcgrasp.stats.rejected[0]")
        page.wait_for_function(f"window.rcgrasp.stats.states > {states} + 20", timeout=60_000)
        assert _text(page, "connection") == "connected"


CONTROLLER = """([what, a, b, c, d]) => {
  const hand = window.rcgrasp.xrDevice.controllers.right;
  if (what === "move") hand.position.set(a, b, c);
  else hand.updateButtonValue(a, b);
}"""


def _target(page) -> list[float]:
    return page.evaluate("window.rcgrasp.target.position.toArray()")


def _press(page, button: str) -> None:
    page.evaluate(CONTROLLER, ["button", button, 1, 0, 0])
    page.wait_for_timeout(400)  # the page samples the gamepad at 20 Hz
    page.evaluate(CONTROLLER, ["button", button, 0, 0, 0])
    page.wait_for_timeout(400)


def test_an_emulated_quest_controller_calibrates_moves_grips_and_clutches(browser, tmp_path):
    with _robot_and_bridge(tmp_path) as (url, _):
        page = browser.new_page()
        page.goto(url + "&emulate=quest3")
        page.wait_for_function("window.rcgrasp.state !== null && window.rcgrasp.xrDevice", timeout=180_000)
        page.click("#enter-vr")
        page.wait_for_function("window.rcgrasp.presenting", timeout=30_000)
        page.evaluate(CONTROLLER, ["move", 0.2, 1.3, -0.4, 0])
        _press(page, "thumbstick")  # calibrate: the controller now stands for the hand where it is
        tcp = page.evaluate("window.rcgrasp.state.tcp_position")
        assert _target(page) == pytest.approx(tcp, abs=0.01)
        _press(page, "a-button")  # start an episode
        page.wait_for_function("window.rcgrasp.state.status === 'running'", timeout=30_000)
        start = _target(page)
        page.evaluate(CONTROLLER, ["move", 0.25, 1.3, -0.4, 0])  # 5 cm along the world x = the base x
        page.wait_for_timeout(400)
        moved = _target(page)
        assert moved[0] - start[0] == pytest.approx(0.05, abs=0.005) and moved[1:] == pytest.approx(start[1:], abs=0.005)
        page.evaluate(CONTROLLER, ["button", "trigger", 0.7, 0, 0])
        page.wait_for_timeout(400)
        assert page.evaluate("window.rcgrasp.target.gripper") == pytest.approx(0.7, abs=0.01)
        page.evaluate(CONTROLLER, ["button", "squeeze", 1, 0, 0])  # clutch in: the hand moves, the target not
        page.wait_for_timeout(300)
        page.evaluate(CONTROLLER, ["move", 0.35, 1.3, -0.4, 0])
        page.wait_for_timeout(400)
        assert _target(page) == pytest.approx(moved, abs=0.002)
        page.evaluate(CONTROLLER, ["button", "squeeze", 0, 0, 0])  # clutch out, then 2 cm more from here
        page.wait_for_timeout(400)
        page.evaluate(CONTROLLER, ["move", 0.37, 1.3, -0.4, 0])
        page.wait_for_timeout(400)
        assert _target(page)[0] - moved[0] == pytest.approx(0.02, abs=0.005)
        assert page.evaluate("window.rcgrasp.stats.rejected") == [] and page.evaluate("window.rcgrasp.stats.sent") > 20
