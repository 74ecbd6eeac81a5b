"""`rcgrasp render` writes a picture of the workspace that actually shows something."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
from PIL import Image


def test_render_cli_writes_a_non_blank_png(tmp_path):
    out = tmp_path / "scene.png"
    result = subprocess.run([sys.executable, "-m", "orchestrator", "render", "--out", str(out)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    image = np.asarray(Image.open(out).convert("RGB")).astype(float)
    assert image.shape[0] >= 240 and image.shape[1] >= 320
    assert image.std() > 20, "a blank or flat image"
    # the yellow cup is in view: a visible cluster of strongly yellow pixels
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    yellow = (r > 150) & (g > 120) & (b < 80)
    assert yellow.sum() > 100
