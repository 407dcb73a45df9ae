#!/usr/bin/env bash
# Fills a wheelhouse: every pinned package of requirements.txt and constraints.txt for this platform and
# Python, as wheels (sdists are built into wheels here), so that a machine without internet (a lab's
# acquisition PC, a container build) sets the project up with `scripts/setup.sh --from-wheelhouse DIR`.
# Called by `scripts/setup.sh --wheelhouse DIR` (which picks the Python); needs the package index once.
# torch is the CPU build wherever it can be had (scripts/torch_index.sh). DIR gets:
#   *.whl            the wheels
#   MANIFEST.tsv     one line per wheel: package, version, sha256, size in bytes, file name
#   WHEELHOUSE.txt   the Python tag it is for, the requirements' sha256, the torch build, the total size
# Idempotent: a second call with unchanged requirements only checks the wheels against the manifest.
# `scripts/wheelhouse.sh --verify DIR` (what --from-wheelhouse runs first) only checks them.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PYTHON="${BCI_PYTHON:-python3.11}"
log() { printf '[wheelhouse] %s\n' "$*" >&2; }
# every wheel of MANIFEST.tsv there with its sha256 (a copy that went wrong, a wheel deleted or replaced)
# (sets BAD_WHEELS to their names)
verify() {
  BAD_WHEELS=""
  if awk -F'\t' 'NR > 1 && NF != 5 {bad = 1} END {exit !bad}' "$1/MANIFEST.tsv"; then
    log "$1/MANIFEST.tsv is not a manifest of this script (package, version, sha256, size_bytes, file)"; return 1
  fi
  local out
  out="$(cd "$1" && tail -n +2 MANIFEST.tsv | awk -F'\t' '{print $3 "  " $5}' | sha256sum -c --quiet 2>/dev/null)" && return 0
  BAD_WHEELS="$(sed -n 's/: FAILED.*//p' <<<"$out" | tr '\n' ' ')"
  log "wheels missing or not as MANIFEST.tsv of $1 lists them: $BAD_WHEELS"
  return 1
}
if [ "${1:-}" = --verify ]; then
  [ $# -eq 2 ] && [ -f "$2/MANIFEST.tsv" ] || { log "usage: scripts/wheelhouse.sh --verify DIR (a wheelhouse, with MANIFEST.tsv)"; exit 2; }
  verify "$2"; exit
fi
[ $# -eq 1 ] || { log "usage: scripts/setup.sh --wheelhouse DIR (the folder to fill)"; exit 2; }
mkdir -p "$1"
DIR="$(cd "$1" && pwd)"
pytag="$("$PYTHON" -c 'import sys; print("cp%d%d" % sys.version_info[:2])')"
req_hash="$(cat "$ROOT/requirements.txt" "$ROOT/constraints.txt" | sha256sum | cut -d' ' -f1)"

write_manifest() {
  # package, version, sha256, size (bytes), file of each wheel; the name and version from the file name
  (cd "$DIR" && printf 'package\tversion\tsha256\tsize_bytes\tfile\n' && for whl in *.whl; do
     IFS=- read -r name version _ <<<"$whl"
     printf '%s\t%s\t%s\t%s\t%s\n' "$name" "$version" "$(sha256sum "$whl" | cut -d' ' -f1)" "$(stat -c %s "$whl")" "$whl"
   done) > "$DIR/MANIFEST.tsv"
}

if grep -qx "requirements_sha256=$req_hash" "$DIR/WHEELHOUSE.txt" 2>/dev/null \
   && grep -qx "python=$pytag" "$DIR/WHEELHOUSE.txt" && verify "$DIR"; then
  log "$DIR is up to date for these requirements ($(($(wc -l < "$DIR/MANIFEST.tsv") - 1)) wheels, $(du -sh "$DIR" | cut -f1))"
  exit 0
fi

start_s=$(date +%s)
for whl in ${BAD_WHEELS:-}; do rm -f "$DIR/$whl"; done   # fetched again below
rm -f "$DIR/WHEELHOUSE.txt"   # written again once the wheelhouse is complete
PIP_VENV="$(mktemp -d)"
trap 'rm -rf "$PIP_VENV"' EXIT
"$PYTHON" -m venv "$PIP_VENV"
# shellcheck disable=SC1091
. "$ROOT/scripts/torch_index.sh"
bci_torch_args "$PIP_VENV/bin/python"
log "downloading and building the wheels into $DIR (torch $torch_why)"
"$PIP_VENV/bin/python" -m pip wheel --quiet --disable-pip-version-check ${BCI_PIP_ARGS:-} "${TORCH_ARGS[@]}" \
    --wheel-dir "$DIR" -r "$ROOT/requirements.txt" -c "$ROOT/constraints.txt" 2> >(grep -v "^WARNING: Location" >&2)
# a venv made offline has ensurepip's own pip and setuptools; the pinned ones come along in case a build needs them
"$PIP_VENV/bin/python" -m pip wheel --quiet --disable-pip-version-check --wheel-dir "$DIR" \
    "setuptools==$(sed -n 's/^setuptools==//p' "$ROOT/constraints.txt")"
# what an offline install resolves to from DIR alone (pip --no-index, as --from-wheelhouse runs it); any
# other wheel (of an earlier pin) is removed, so the manifest lists exactly what an install takes. No pip
# configuration applies here: a find-links folder of this machine's would otherwise stand in for DIR.
env -u PIP_FIND_LINKS -u PIP_EXTRA_INDEX_URL -u PIP_INDEX_URL -u PIP_CONSTRAINT PIP_CONFIG_FILE=/dev/null \
  "$PIP_VENV/bin/python" -m pip install --quiet --disable-pip-version-check --dry-run --ignore-installed \
    --no-index --find-links "$DIR" --report "$PIP_VENV/resolved.json" -r "$ROOT/requirements.txt" -c "$ROOT/constraints.txt" \
  || { log "pip cannot resolve the requirements from $DIR alone (above: what is missing)"; exit 1; }
"$PIP_VENV/bin/python" - "$PIP_VENV/resolved.json" "$DIR" <<'PY'
import json, os, sys, urllib.parse
used = {os.path.basename(urllib.parse.unquote(urllib.parse.urlparse(item["download_info"]["url"]).path))
        for item in json.load(open(sys.argv[1]))["install"]}
for name in os.listdir(sys.argv[2]):
    if name.endswith(".whl") and name not in used and not name.startswith("setuptools-"):
        os.remove(os.path.join(sys.argv[2], name))
PY
leftover="$(find "$DIR" -maxdepth 1 -type f ! -name '*.whl' ! -name MANIFEST.tsv ! -name WHEELHOUSE.txt -printf '%f ')"
[ -z "$leftover" ] || { log "not wheels (pip could not build them): $leftover"; exit 1; }
write_manifest
torch_whl="$(cd "$DIR" && ls torch-*.whl | head -1)"
case "$torch_whl" in *+cpu*) torch_build="CPU build ($torch_whl)" ;; *) torch_build="CUDA build ($torch_whl; its nvidia-* wheels are in the wheelhouse too)" ;; esac
total_bytes="$(tail -n +2 "$DIR/MANIFEST.tsv" | awk -F'\t' '{s += $4} END {print s}')"
count="$(($(wc -l < "$DIR/MANIFEST.tsv") - 1))"
cat > "$DIR/WHEELHOUSE.txt" <<TXT
python=$pytag
platform=$("$PYTHON" -c 'import sysconfig; print(sysconfig.get_platform())')
requirements_sha256=$req_hash
torch=$torch_build
wheels=$count
total_bytes=$total_bytes
TXT
log "$count wheels, $((total_bytes / 1048576)) MiB, torch the $torch_build, in $(( $(date +%s) - start_s )) s: $DIR"
log "manifest: $DIR/MANIFEST.tsv; set up from it (no network): scripts/setup.sh --from-wheelhouse $DIR"
