#!/usr/bin/env bash
# Installs Foxglove's reference WebSocket client (@foxglove/ws-protocol, with @foxglove/rosmsg and
# @foxglove/rosmsg2-serialization to decode CDR by the advertised schema) into tests/foxglove_client/,
# exactly as its package-lock.json pins it, with the machine's npm. Idempotent: nothing is done when
# node_modules matches the lock. Exit 3 when node or npm is not installed.
set -euo pipefail
DIR="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/tests/foxglove_client"
for tool in node npm; do
  command -v "$tool" >/dev/null 2>&1 || { echo "[foxglove client] $tool is not installed" >&2; exit 3; }
done
stamp="$DIR/node_modules/.package-lock.sha256"
want="$(sha256sum "$DIR/package-lock.json" | cut -d' ' -f1)"
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
  exit 0
fi
(cd "$DIR" && npm ci --no-audit --no-fund --loglevel=error >&2)
echo "$want" > "$stamp"
