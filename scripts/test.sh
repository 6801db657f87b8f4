#!/usr/bin/env bash
# The test suite on a fresh machine: set up (idempotent), then the default (not slow) tests.
# Rendering tests run on Mesa's lavapipe CPU Vulkan driver, which setup.sh installs when needed.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
cd "$ROOT"
# One pytest worker per core (pytest-xdist); RLMAN_TEST_WORKERS=1 runs them one after another.
workers="${RLMAN_TEST_WORKERS:-$(nproc)}"
exec .venv/bin/python -m pytest -q -W ignore::DeprecationWarning -n "$workers" --dist worksteal "$@"
