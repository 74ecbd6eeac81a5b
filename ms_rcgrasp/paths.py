"""Where the packaged assets live, resolved from this file so a wheel install finds them too."""

from pathlib import Path

ASSET_DIR = Path(__file__).resolve().parent / "assets"
ARM_URDF = ASSET_DIR / "robots" / "rcgrasp_arm" / "rcgrasp_arm.urdf"
CUP_DIR = ASSET_DIR / "objects" / "cup"
