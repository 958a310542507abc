#!/usr/bin/env bash
# One-shot, idempotent set-up: a Vulkan driver SAPIEN can render with, a virtual environment in
# .venv with torch 2.13.0 (CPU) and SAPIEN 3.0.3, the robmrag package (editable) and its Jupyter
# kernel. Re-running it is fast and changes nothing when everything is already in place.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${ROBMRAG_VENV:-.venv}
PY=${PYTHON:-python3}
log() { printf '[setup] %s\n' "$*"; }

# --- 1. Vulkan: SAPIEN 3 renders through Vulkan. Without a GPU driver it needs Mesa's lavapipe
#        >= 24.3 (Debian 12 ships 22.3; bookworm-backports ships 25.x).
lavapipe_ok() {
  local v
  v=$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null || true)
  [ -n "$v" ] && dpkg --compare-versions "$v" ge 24.3 && dpkg-query -W libvulkan1 >/dev/null 2>&1
}
nvidia_vulkan_ok() { ls /usr/share/vulkan/icd.d/nvidia_icd.json /etc/vulkan/icd.d/nvidia_icd.json >/dev/null 2>&1; }
if nvidia_vulkan_ok; then
  log "NVIDIA Vulkan driver present"
elif lavapipe_ok; then
  log "lavapipe $(dpkg-query -W -f='${Version}' mesa-vulkan-drivers) present"
elif command -v apt-get >/dev/null 2>&1 && grep -q 'bookworm' /etc/os-release 2>/dev/null; then
  log "installing Mesa lavapipe from bookworm-backports"
  SUDO=""; [ "$(id -u)" = 0 ] || SUDO=sudo
  if ! grep -rqs 'bookworm-backports' /etc/apt/sources.list /etc/apt/sources.list.d/; then
    $SUDO tee /etc/apt/sources.list.d/bookworm-backports.sources >/dev/null <<'SRC'
Types: deb
URIs: http://deb.debian.org/debian
Suites: bookworm-backports
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
SRC
  fi
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq -t bookworm-backports \
    mesa-vulkan-drivers libvulkan1 >/dev/null
  lavapipe_ok || { echo "[setup] lavapipe >= 24.3 could not be installed" >&2; exit 1; }
elif command -v apt-get >/dev/null 2>&1; then
  log "installing mesa-vulkan-drivers from the distribution (needs Mesa >= 24.3)"
  SUDO=""; [ "$(id -u)" = 0 ] || SUDO=sudo
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq mesa-vulkan-drivers libvulkan1 >/dev/null
else
  log "WARNING: no apt-get; install a Vulkan driver (Mesa lavapipe >= 24.3 or a GPU driver) yourself"
fi

# --- 2. The virtual environment.
[ -x "$VENV/bin/python" ] || { log "creating $VENV"; "$PY" -m venv "$VENV"; }
PIP=("$VENV/bin/python" -m pip --disable-pip-version-check -q)
stamp="$VENV/.robmrag-setup"
want=$(cat pyproject.toml scripts/setup.sh | sha256sum | cut -c1-16)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  # torch first and pinned: an unpinned torch (asked for by any dependency) pulls a CUDA build.
  "${PIP[@]}" install "torch==2.13.0"
  "${PIP[@]}" install -e ".[dev]"
  # open-clip-torch and timm pull torchvision from PyPI, whose build does not import beside the
  # CPU torch 2.13 ("operator torchvision::nms does not exist") and then breaks transformers'
  # imports too. Remove it when it cannot import; the project never needs torchvision itself.
  if ! "$VENV/bin/python" -c "import torchvision" >/dev/null 2>&1; then
    "${PIP[@]}" uninstall -y torchvision
  fi
  echo "$want" > "$stamp"
else
  log "python packages up to date"
fi

# --- 3. The Jupyter kernel the papermill runner uses (inside the venv, so nothing global changes).
if [ ! -f "$VENV/share/jupyter/kernels/robmrag/kernel.json" ]; then
  "$VENV/bin/python" -m ipykernel install --sys-prefix --name robmrag --display-name "robmrag" >/dev/null
fi

# --- 4. DVC: the repository ships .dvc/; nothing to do unless it is missing.
[ -d .dvc ] || "$VENV/bin/dvc" init -q
log "ready: $("$VENV/bin/python" -c 'import torch, sapien; print("torch", torch.__version__, "sapien", sapien.__version__)')"
