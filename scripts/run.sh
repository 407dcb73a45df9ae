#!/usr/bin/env bash
# The README's run command: sets up (idempotent), then runs the graph on the embedded default.
# Arguments go to run_pipeline.py, e.g. scripts/run.sh --emg --speed 5 --record run.mcap
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
# shellcheck disable=SC1091
source "$ROOT/scripts/env.sh"
exec python "$ROOT/run_pipeline.py" "$@"
