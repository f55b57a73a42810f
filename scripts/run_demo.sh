#!/usr/bin/env bash
# The README's main command: set up from nothing (or reuse the venv), then run the main job,
# evlc-demo (the simulated three-robot experiment through the ROS graph; options pass on).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/scripts/setup.sh"
cd "$ROOT"
exec "$ROOT/.venv/bin/evlc-demo" "$@"
