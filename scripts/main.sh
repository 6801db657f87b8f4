#!/usr/bin/env bash
# The main job on a fresh machine: set up (idempotent), then create every task, run its scripted
# expert and save endoscope images and a video of each under outputs/showcase.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
cd "$ROOT"
exec .venv/bin/python -m rlman_ms.showcase --out outputs/showcase "$@"
