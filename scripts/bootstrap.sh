#!/usr/bin/env bash
# Idempotent set-up for ms_rcgrasp on a Debian 12 (bookworm) machine with no GPU.
#
# Why each step exists (see docs/setup.md):
#  - SAPIEN 3 needs a Vulkan device even for state observations; bookworm's own Mesa 22.3 lavapipe
#    lacks the external-memory extensions SAPIEN uses, Mesa 25 from bookworm-backports has them.
#  - torch is installed first and pinned to the CPU wheel on this machine's disk, so that resolving
#    the project does not pull a multi-GB CUDA build.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${RCGRASP_VENV:-$ROOT/.venv}"
PYTHON="${PYTHON:-$(command -v python3.11 || command -v python3)}"
TORCH_VERSION="${RCGRASP_TORCH_VERSION:-2.13.0}"
STAMP="$VENV/.rcgrasp-installed"

log() { printf '[bootstrap] %s\n' "$*"; }

as_root() {
  if [ "$(id -u)" -eq 0 ]; then "$@"; elif command -v sudo >/dev/null; then sudo "$@"; else
    log "need root for: $*"; return 1; fi
}

# libusb-1.0-0: open3d's native module links against it even when no device is used.
# chromium: the operator page's browser tests (Playwright drives Debian's build; nothing is downloaded).
# npm: the operator page's pinned three.js (install_page below).
SYSTEM_PACKAGES="libvulkan1 vulkan-tools libegl1 libgl1 libgomp1 libusb-1.0-0 chromium"

have_system_packages() {
  local v
  v=$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null || true)
  # shellcheck disable=SC2086
  [ -n "$v" ] && dpkg --compare-versions "$v" ge 24 && dpkg -s $SYSTEM_PACKAGES >/dev/null 2>&1
}

install_system_packages() {
  if have_system_packages; then
    log "system packages present (mesa-vulkan-drivers $(dpkg-query -W -f='${Version}' mesa-vulkan-drivers))"
    return
  fi
  if ! command -v apt-get >/dev/null; then
    log "not a Debian system: install Mesa >= 24 lavapipe (mesa-vulkan-drivers), libvulkan1, libegl1, libgl1 yourself"
    return
  fi
  local src=/etc/apt/sources.list.d/bookworm-backports.sources
  if [ ! -f "$src" ]; then
    log "adding bookworm-backports apt source"
    as_root tee "$src" >/dev/null <<'SRC'
Types: deb
URIs: http://deb.debian.org/debian
Suites: bookworm-backports
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
SRC
  fi
  log "installing $SYSTEM_PACKAGES and Mesa from bookworm-backports"
  as_root apt-get update -qq
  # shellcheck disable=SC2086
  DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq $SYSTEM_PACKAGES >/dev/null
  DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers >/dev/null
}

install_python_env() {
  if [ ! -x "$VENV/bin/python" ]; then
    log "creating virtual environment $VENV"
    "$PYTHON" -m venv "$VENV"
  fi
  local pip="$VENV/bin/python -m pip"
  local want
  want="$(sha1sum "$ROOT/pyproject.toml" | cut -d' ' -f1)"
  if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$want" ]; then
    log "python environment up to date"
    return
  fi
  $pip install -q --upgrade pip
  if ! "$VENV/bin/python" -c "import torch, sys; sys.exit(torch.__version__.split('+')[0] != '$TORCH_VERSION')" 2>/dev/null; then
    log "installing torch==$TORCH_VERSION (CPU wheel) before the project"
    $pip install -q "torch==$TORCH_VERSION"
  fi
  log "installing ms_rcgrasp with dev extras"
  $pip install -q -e "$ROOT[dev]"
  echo "$want" >"$STAMP"
}

check_render_device() {
  log "checking that SAPIEN finds a Vulkan render device"
  if ! "$VENV/bin/python" - <<'PY'
import sys
try:
    import sapien.render as r
    r.RenderSystem("cpu")
except Exception as exc:  # noqa: BLE001 - any failure here means the same fix
    print(f"SAPIEN could not create a CPU render device: {exc}", file=sys.stderr)
    sys.exit(1)
PY
  then
    cat >&2 <<'MSG'
[bootstrap] ERROR: no usable Vulkan device for SAPIEN.
  Debian 12's own mesa-vulkan-drivers (Mesa 22.3) is too old. Fix:
    add the bookworm-backports apt source (see docs/setup.md) and run
    apt-get install -y libvulkan1 libegl1 libgl1 && apt-get install -y -t bookworm-backports mesa-vulkan-drivers
MSG
    exit 1
  fi
  log "render device OK"
}

check_open3d() {
  if ! "$VENV/bin/python" -c "import open3d" 2>/dev/null; then
    log "ERROR: open3d does not import; its native module needs libusb-1.0-0 and libgomp1 (apt-get install -y libusb-1.0-0 libgomp1)"
    "$VENV/bin/python" -c "import open3d" || true
    exit 1
  fi
}

install_page() {
  # three.js and urdf-loader for the operator page, pinned by ms_rcgrasp/teleop/web/package-lock.json (integrity
  # hashes) and copied into web/vendor/, which the bridge serves: no CDN when the page runs.
  local web="$ROOT/ms_rcgrasp/teleop/web" want
  want="$(sha1sum "$web/package-lock.json" | cut -d' ' -f1)"
  if [ -f "$web/vendor/.installed" ] && [ "$(cat "$web/vendor/.installed")" = "$want" ]; then
    log "operator page's three.js and urdf-loader present"
    return
  fi
  if ! command -v npm >/dev/null; then
    log "installing npm (the operator page's three.js comes from the npm registry)"
    DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq npm >/dev/null
  fi
  log "installing the operator page's three.js and urdf-loader (npm ci)"
  npm ci --prefix "$web" --no-audit --no-fund --silent
  mkdir -p "$web/vendor"
  cp "$web/node_modules/three/build/three.module.js" "$web/node_modules/three/build/three.core.js" \
     "$web/node_modules/three/LICENSE" "$web/vendor/"
  cp "$web/node_modules/iwer/build/iwer.module.js" "$web/vendor/"
  # three's loaders that urdf-loader imports (STL, Collada) and the cup's (OBJ), served under the
  # import map's three/addons/; urdf-loader (Apache-2.0, its package.json says so) builds the robot
  local jsm="$web/node_modules/three/examples/jsm"
  mkdir -p "$web/vendor/addons/loaders/collada" "$web/vendor/urdf-loader"
  cp "$jsm/loaders/STLLoader.js" "$jsm/loaders/ColladaLoader.js" "$jsm/loaders/TGALoader.js" "$jsm/loaders/OBJLoader.js" \
     "$web/vendor/addons/loaders/"
  cp "$jsm/loaders/collada/"*.js "$web/vendor/addons/loaders/collada/"
  cp "$web/node_modules/urdf-loader/src/URDFLoader.js" "$web/node_modules/urdf-loader/src/URDFClasses.js" \
     "$web/node_modules/urdf-loader/package.json" "$web/vendor/urdf-loader/"
  echo "$want" >"$web/vendor/.installed"
}

install_system_packages
install_python_env
install_page
check_render_device
check_open3d
