#!/usr/bin/env bash
# The README's test command: sets up (idempotent), then runs the whole test suite.
# Extra arguments go to pytest, e.g. scripts/test.sh tests/bci_data -k preprocessing
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
# shellcheck disable=SC1091
source "$ROOT/scripts/env.sh"
cd "$ROOT"
exec python -m pytest "$@"
