#!/usr/bin/env bash
# Idempotent setup of a fresh Debian 12/13 machine: Vulkan CPU driver (when no Vulkan device
# is usable), a venv in .venv, torch 2.13.0 (CPU build), and rlman_ms in editable mode.
# Safe to run any number of times; each step is skipped when already done.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${RLMAN_VENV:-$ROOT/.venv}"
PY="${PYTHON:-python3}"

log() { printf '[setup] %s\n' "$*" >&2; }
as_root() { if [ "$(id -u)" = 0 ]; then "$@"; elif command -v sudo >/dev/null; then sudo "$@"; else "$@"; fi; }

# --- 1. Vulkan: SAPIEN needs VK_KHR_external_semaphore_fd, which lavapipe has from Mesa 24.3.
have_gpu_icd() {
  # An NVIDIA (or other vendor) ICD counts as a usable device.
  ls /usr/share/vulkan/icd.d/nvidia*.json /etc/vulkan/icd.d/nvidia*.json >/dev/null 2>&1
}
mesa_ok() {
  local v
  v=$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null || true)
  [ -n "$v" ] || return 1
  dpkg --compare-versions "$v" ge 24.3 || return 1
  dpkg-query -W -f='${Status}' libvulkan1 2>/dev/null | grep -q "install ok installed"
}
setup_vulkan() {
  if [ "${RLMAN_SKIP_SYSTEM:-0}" = 1 ]; then log "RLMAN_SKIP_SYSTEM=1: not touching system packages"; return; fi
  if have_gpu_icd; then log "vendor Vulkan ICD found"; return; fi
  if mesa_ok; then log "Mesa lavapipe >= 24.3 present"; return; fi
  if ! command -v apt-get >/dev/null; then
    log "WARNING: no apt-get; install Mesa >= 24.3 (lavapipe) yourself for rendering"; return
  fi
  local codename
  codename=$(. /etc/os-release && echo "${VERSION_CODENAME:-}")
  log "installing Mesa lavapipe Vulkan driver for Debian '$codename'"
  if [ "$codename" = bookworm ]; then
    if ! grep -rqs "bookworm-backports" /etc/apt/sources.list /etc/apt/sources.list.d/; then
      printf 'Types: deb\nURIs: http://deb.debian.org/debian\nSuites: bookworm-backports\nComponents: main\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n' \
        | as_root tee /etc/apt/sources.list.d/bookworm-backports.sources >/dev/null
    fi
    as_root apt-get update -qq
    DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq -t bookworm-backports \
      mesa-vulkan-drivers libvulkan1 >/dev/null
  else
    as_root apt-get update -qq
    DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq mesa-vulkan-drivers libvulkan1 >/dev/null
  fi
  mesa_ok || log "WARNING: Mesa >= 24.3 still not installed; rendering tests will fail"
}

# --- 2. venv, torch first (the CPU build on this disk), then the package.
setup_python() {
  if [ ! -x "$VENV/bin/python" ]; then
    log "creating venv $VENV"
    "$PY" -m venv "$VENV"
  fi
  local vpy="$VENV/bin/python"
  # pip, quiet unless it fails (then its whole output, less the warnings about absent
  # find-links folders that some machines' pip.conf names).
  pipq() {
    local out rc=0
    out=$("$vpy" -m pip "$@" 2>&1) || rc=$?
    if [ "$rc" != 0 ]; then printf '%s\n' "$out" | grep -v "^WARNING: Location" >&2; fi
    return $rc
  }
  local stamp="$VENV/.rlman_installed"
  local want
  want=$(cat "$ROOT/pyproject.toml" | sha1sum | cut -d' ' -f1)
  if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] && "$vpy" -c "import rlman_ms, torch, mani_skill" 2>/dev/null; then
    log "venv up to date"; return
  fi
  pipq install -q --upgrade pip
  if ! "$vpy" -c "import torch" 2>/dev/null; then
    log "installing torch==2.13.0 (CPU build)"
    pipq install -q torch==2.13.0
  fi
  log "installing rlman_ms (editable) and its dependencies"
  pipq install -q -e "$ROOT[dev]"
  echo "$want" > "$stamp"
}

setup_vulkan
setup_python
log "done: $VENV"
