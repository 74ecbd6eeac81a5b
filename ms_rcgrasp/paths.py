"""Where the assets live: the top-level `assets/` folder of a source checkout, which the wheel
ships as `ms_rcgrasp/assets` (pyproject's package-dir), so an installed package finds them too."""

from pathlib import Path

_PACKAGED = Path(__file__).resolve().parent / "assets"
ASSET_DIR = _PACKAGED if _PACKAGED.is_dir() else Path(__file__).resolve().parents[1] / "assets"
ARM_URDF = ASSET_DIR / "robots" / "rcgrasp_arm" / "rcgrasp_arm.urdf"
CUP_DIR = ASSET_DIR / "objects" / "cup"
