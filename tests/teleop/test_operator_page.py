"""The operator page in a real browser (Debian's chromium, headless, driven by Playwright): the
teleop client, the bridge and the page in synthetic mode record an episode from the page's targets.

WebXR itself is not exercised here (no headset, and no WebXR emulator is driven): the XR mode's
controller mapping is the one part of the page only a headset checks (docs/teleop-protocol.md).
Set RCGRASP_SCREENSHOTS=DIR to keep the page's screenshot (the README's comes from here).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from playwright.sync_api import sync_playwright

from ms_rcgrasp.teleop.demos import DemoSet

from ..net import free_endpoint

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
pytestmark = pytest.mark.slow


def _cli(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "ms_rcgrasp.cli", *args], stdout=subprocess.PIPE,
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


def test_the_page_records_an_episode_through_the_bridge(browser, tmp_path):
    endpoint, port = free_endpoint(), free_endpoint().rsplit(":", 1)[1]
    teleop = _cli("teleop", "--session", "page", "--listen", endpoint, "--out", str(tmp_path / "demos"),
                  "--episodes", "1", "--operator-id", "web")
    bridge = _cli("operator-web", "--session", "page", "--connect", endpoint, "--listen", f"127.0.0.1:{port}",
                  "--cert-dir", str(tmp_path / "cert"))
    try:
        url = _page_url(bridge)
        refused = browser.new_page()
        refused.goto(re.sub(r"token=\S+", "token=wrong", url))
        refused.wait_for_function("document.getElementById('connection').textContent.includes('refused')")
        refused.close()
        page = browser.new_page()
        page.goto(url + "&synthetic=1")
        page.wait_for_function("window.rcgrasp && window.rcgrasp.state && window.rcgrasp.state.status === 'running'"
                               " && window.rcgrasp.state.task_index >= 1", timeout=180_000)
        # the HUD shows the state the page received
        state = page.evaluate("window.rcgrasp.state")
        assert _text(page, "task").startswith(str(state["task_index"])) and _text(page, "status") == state["status"]
        assert _text(page, "connection") == "connected" and len(state["link_points"]) >= 7
        if os.environ.get("RCGRASP_SCREENSHOTS"):
            page.screenshot(path=str(Path(os.environ["RCGRASP_SCREENSHOTS"]) / "operator-page.png"))
        assert teleop.wait(timeout=180) == 0, teleop.stdout.read()
        page.wait_for_function("window.rcgrasp.state.status === 'success'", timeout=10_000)
        assert page.evaluate("window.rcgrasp.stats.rejected") == []
    finally:
        for process in (teleop, bridge):
            process.terminate()
            process.wait(timeout=20)
    summary = DemoSet(tmp_path / "demos").summary()
    assert summary["episodes"] == 1 and summary["successful"] == 1, summary
