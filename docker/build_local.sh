#!/usr/bin/env bash
# Builds the image of docker/Dockerfile.wheelhouse (ROS 2 from its PyPI wheels, every Python package from
# a wheelhouse, on a local Debian bookworm base) with podman or docker, runs the README's main job in it
# and the project's topic tool against the graph running in the container, and prints what each gave.
#
#   docker/build_local.sh [--work DIR] [--tag NAME] [--base IMAGE | --debootstrap] [--no-run] [--remove]
#
#   --work DIR      where the wheelhouse, the debootstrap tree and the run folder go
#                   (default $BCI_IMAGE_WORK or ~/.cache/bci_copilot_image; about 1 GB)
#   --tag NAME      the image's tag (default localhost/bci-copilot:wheelhouse)
#   --base IMAGE    build FROM this image (a Debian bookworm one), e.g. debian:bookworm where it can be pulled
#   --debootstrap   (re)make the base localhost/bci-copilot-base:bookworm with debootstrap; without --base
#                   it is made when missing (debootstrap is installed with apt-get if absent, as root)
#   --no-run        build only
#   --no-build      run the image already built under --tag (no wheelhouse, no build)
#   --remove        remove the image (and the base this script made) at the end; with podman the build
#                   then keeps no intermediate images (--layers=false)
#   --realtime      run with --cap-add=SYS_NICE, so the nodes take SCHED_FIFO at 1x; on a host with
#                   real-time group scheduling (cgroup v1 cpu.rt_runtime_us), also --cpu-rt-runtime (a
#                   container's default budget there is 0 us, and SCHED_FIFO is refused even with the
#                   capability), giving podman's parent cgroup that budget first where it has none
#   --run-args "…"  extra arguments for the main job (default: none, i.e. what scripts/run.sh runs)
#
# The engine: podman where installed, else docker with a reachable daemon, else podman installed with
# apt-get (as root). A podman that refuses its default limits on this host gets
# --ulimit nofile=1024:1024 --ulimit nproc=1024:1024 on every build and run (checked with one
# container first). Ends with one JSON line, `summary: {...}`, of what it measured.
# Exit: 0 built and (unless --no-run) every window decoded; 1 a step failed; 2 bad arguments; 3 no engine.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
WORK="${BCI_IMAGE_WORK:-$HOME/.cache/bci_copilot_image}"
TAG=localhost/bci-copilot:wheelhouse
BASE_TAG=localhost/bci-copilot-base:bookworm
BASE="" DEBOOTSTRAP=0 RUN=1 REMOVE=0 RUN_ARGS="" CAPS=() REALTIME=0 BUILD_IMAGE=1
log() { printf '[build_local] %s\n' "$*" >&2; }
die() { log "$2"; exit "$1"; }
while [ $# -gt 0 ]; do
  case "$1" in
    --work) WORK="${2:?--work needs a folder}"; shift ;;
    --tag) TAG="${2:?--tag needs a name}"; shift ;;
    --base) BASE="${2:?--base needs an image}"; shift ;;
    --debootstrap) DEBOOTSTRAP=1 ;;
    --no-run) RUN=0 ;;
    --no-build) BUILD_IMAGE=0 ;;
    --remove) REMOVE=1 ;;
    --realtime) CAPS=(--cap-add=SYS_NICE); REALTIME=1 ;;
    --run-args) RUN_ARGS="${2?--run-args needs a string}"; shift ;;
    -h|--help) sed -n '2,28p' "$0"; exit 0 ;;
    *) die 2 "unknown argument '$1' (see --help)" ;;
  esac
  shift
done
mkdir -p "$WORK"; WORK="$(cd "$WORK" && pwd)"
NAME="bci-copilot-run-$$"
MADE_BASE=0

pick_engine() {
  if command -v podman >/dev/null 2>&1; then ENGINE=podman
  elif command -v docker >/dev/null 2>&1 && docker info >/dev/null 2>&1; then ENGINE=docker
  elif [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    log "no podman and no reachable docker daemon: installing podman with apt-get"
    { apt-get install -y -qq podman runc >/dev/null 2>&1 || { apt-get update -qq && apt-get install -y -qq podman runc >/dev/null; }; } \
      || die 3 "could not install podman"
    ENGINE=podman
  else
    die 3 "no container engine: install podman or docker (or run this as root where apt-get works)"
  fi
  LIMITS=()
}

# a podman that cannot set its default rlimits here ("error setting rlimit type 7") gets ones it can
check_limits() {
  local image="$1"
  [ "$ENGINE" = podman ] || return 0
  if ! podman run --rm "$image" true >/dev/null 2>&1; then
    LIMITS=(--ulimit nofile=1024:1024 --ulimit nproc=1024:1024)
    podman run --rm "${LIMITS[@]}" "$image" true >/dev/null \
      || die 1 "$ENGINE cannot run a container from $image here, not even with ${LIMITS[*]}"
    log "this host's $ENGINE needs ${LIMITS[*]} (its defaults are refused); added to every build and run"
  fi
}

make_base() {
  command -v debootstrap >/dev/null 2>&1 || { [ "$(id -u)" = 0 ] && apt-get install -y -qq debootstrap >/dev/null; } \
    || die 1 "debootstrap is missing (apt-get install debootstrap), or give --base IMAGE"
  local tree="$WORK/rootfs-bookworm" s; s=$(date +%s)
  rm -rf "$tree"
  log "making the base $BASE_TAG with debootstrap --variant=minbase bookworm (a few minutes)"
  debootstrap --variant=minbase bookworm "$tree" "${BCI_DEBIAN_MIRROR:-http://deb.debian.org/debian}" \
    > "$WORK/debootstrap.log" 2>&1 || { tail -5 "$WORK/debootstrap.log" >&2; die 1 "debootstrap failed (log: $WORK/debootstrap.log)"; }
  tar -C "$tree" -c . | "$ENGINE" import - "$BASE_TAG" >/dev/null
  rm -rf "$tree"
  MADE_BASE=1; BASE_S=$(( $(date +%s) - s ))
}

# real-time group scheduling (cgroup v1): a container's SCHED_FIFO needs a real-time budget of its own
rt_budget() {
  local us="${BCI_CPU_RT_RUNTIME_US:-400000}" parent=/sys/fs/cgroup/cpu/libpod_parent/cpu.rt_runtime_us
  [ "$REALTIME" = 1 ] && [ -f /sys/fs/cgroup/cpu/cpu.rt_runtime_us ] || return 0
  CAPS+=(--cpu-rt-runtime="$us")
  if [ "$ENGINE" = podman ] && [ -w "$parent" ] && [ "$(cat "$parent")" -lt "$us" ]; then
    log "real-time group scheduling on this host: podman's parent cgroup gets a budget of $us us a period ($parent)"
    echo "$us" > "$parent"
  fi
}

image_size_mb() { "$ENGINE" image inspect --format '{{.Size}}' "$1" | awk '{printf "%d", $1 / 1e6}'; }

# the build's working containers (buildah's, listed with --external) that were not there before it
build_containers() { [ "$ENGINE" = podman ] && podman ps -a --external --format '{{.ID}} {{.Command}}' 2>/dev/null | awk '$2 == "buildah" {print $1}' || true; }

cleanup() {
  "$ENGINE" rm -f "$NAME" >/dev/null 2>&1 || true
  local c
  for c in $(build_containers); do   # an interrupted build leaves its working container behind
    grep -qx "$c" <<<"$BEFORE_BUILD" || podman rm -f --storage "$c" >/dev/null 2>&1 || true
  done
  if [ "$REMOVE" = 1 ]; then
    "$ENGINE" rmi -f "$TAG" >/dev/null 2>&1 || true
    [ "$MADE_BASE" = 0 ] || "$ENGINE" rmi -f "$BASE_TAG" >/dev/null 2>&1 || true
  fi
}

pick_engine
BEFORE_BUILD="$(build_containers)"
trap cleanup EXIT
trap 'exit 130' INT TERM
BASE_S=0 WHEELHOUSE_S=0 WHEELHOUSE_MB=0 BUILD_S=0
if [ "$BUILD_IMAGE" = 0 ]; then
  "$ENGINE" image inspect "$TAG" >/dev/null 2>&1 || die 1 "--no-build: no image $TAG here (build it first)"
  BASE="$TAG"
elif [ -z "$BASE" ]; then
  BASE="$BASE_TAG"
  if [ "$DEBOOTSTRAP" = 1 ] || ! "$ENGINE" image inspect "$BASE_TAG" >/dev/null 2>&1; then make_base; fi
fi
check_limits "$BASE"

summary() {
  printf 'summary: {"engine": "%s", "base": "%s", "base_s": %s, "wheelhouse_s": %s, "wheelhouse_mb": %s, "build_s": %s, "image_mb": %s%s}\n' \
    "$ENGINE" "$BASE" "$BASE_S" "$WHEELHOUSE_S" "$WHEELHOUSE_MB" "$BUILD_S" "$SIZE_MB" "${1:-}"
}
build_image() {
  # ---- the wheelhouse (scripts/setup.sh --wheelhouse: idempotent) --------------------------------
  s=$(date +%s)
  bash "$ROOT/scripts/setup.sh" --wheelhouse "$WORK/wheelhouse"
  WHEELHOUSE_S=$(( $(date +%s) - s ))
  WHEELHOUSE_MB=$(awk -F= '$1 == "total_bytes" {printf "%d", $2 / 1048576}' "$WORK/wheelhouse/WHEELHOUSE.txt")

  # ---- the image -----------------------------------------------------------------------------------
  BUILD=("$ENGINE" build "${LIMITS[@]}")
  [ "$ENGINE" = docker ] && BUILD=(docker buildx build --load)
  [ "$ENGINE" = podman ] && [ "$REMOVE" = 1 ] && BUILD+=(--layers=false)
  log "building $TAG FROM $BASE with $ENGINE (apt-get, the set-up from the wheelhouse, the default models' training)"
  s=$(date +%s)
  "${BUILD[@]}" --network host -f "$ROOT/docker/Dockerfile.wheelhouse" --build-arg BASE="$BASE" \
    --build-context wheelhouse="$WORK/wheelhouse" --label org.bci-copilot.image=wheelhouse -t "$TAG" "$ROOT" \
    > "$WORK/build.log" 2>&1 || { tail -30 "$WORK/build.log" >&2; die 1 "the image build failed (log: $WORK/build.log)"; }
  BUILD_S=$(( $(date +%s) - s ))
  "$ENGINE" image inspect "$TAG" >/dev/null 2>&1 || die 1 "the build ended without the image $TAG (log: $WORK/build.log)"
  SIZE_MB=$(image_size_mb "$TAG")
  log "built $TAG in $BUILD_S s: $SIZE_MB MB (log: $WORK/build.log)"
}
if [ "$BUILD_IMAGE" = 1 ]; then build_image; else SIZE_MB=$(image_size_mb "$TAG"); fi
[ "$RUN" = 1 ] || { summary; exit 0; }

# ---- the main job in the container, the topic tool against its graph -------------------------------
# No network at all (--network none): the nodes' DDS runs on the container's loopback, and the topic
# tool, started in the same container with `exec`, joins the run's ROS domain there.
RUNS="$WORK/runs"; rm -rf "$RUNS"; mkdir -p "$RUNS"
rt_budget
DOMAIN=$(( 1 + $$ % 100 ))   # 1..100: valid with the default port ranges
log "running the main job in the container (ROS domain $DOMAIN; report to $RUNS/latest)"
s=$(date +%s)
# shellcheck disable=SC2086
"$ENGINE" run -d --name "$NAME" "${LIMITS[@]}" "${CAPS[@]}" --network none -v "$RUNS:/opt/bci-copilot/runs" "$TAG" \
  bash scripts/run.sh --domain-id "$DOMAIN" $RUN_ARGS >/dev/null
ECHO_OUT="$WORK/topic_echo.txt"; : > "$ECHO_OUT"
for _ in $(seq 60); do   # until the decoder publishes (the graph's start takes a few seconds)
  [ "$("$ENGINE" inspect --format '{{.State.Running}}' "$NAME" 2>/dev/null)" = true ] || break
  if "$ENGINE" exec -e ROS_DOMAIN_ID="$DOMAIN" "$NAME" scripts/bci-topic echo /decoder/midpoint -n 3 --timeout 5 \
       > "$ECHO_OUT" 2>&1 && grep -q . "$ECHO_OUT"; then break; fi
  sleep 2
done
RC=$("$ENGINE" wait "$NAME")
RUN_S=$(( $(date +%s) - s ))
"$ENGINE" logs "$NAME" > "$WORK/run.log" 2>&1 || true
log "scripts/bci-topic echo /decoder/midpoint -n 3, in the container while the job ran:"
sed 's/^/    /' "$ECHO_OUT" >&2
[ -f "$RUNS/latest/report.json" ] || { tail -30 "$WORK/run.log" >&2; die 1 "the main job (exit $RC) wrote no report (log: $WORK/run.log)"; }
log "the main job's report from inside the container (exit $RC, $RUN_S s):"
sed 's/^/    /' "$RUNS/latest/report.txt" >&2
read -r EXPECTED DECODED < <(python3 -c 'import json, sys; c = json.load(open(sys.argv[1]))["counts"]; print(c["windows_expected"], c["windows_decoded"])' "$RUNS/latest/report.json")
ECHOED=$(grep -c '^---$' "$ECHO_OUT" || true)
summary ", \"run_s\": $RUN_S, \"run_exit\": $RC, \"windows_expected\": $EXPECTED, \"windows_decoded\": $DECODED, \"midpoints_echoed\": $ECHOED"
[ "$RC" = 0 ] && [ "$DECODED" = "$EXPECTED" ] && [ "$ECHOED" -ge 1 ] \
  || die 1 "not every window decoded ($DECODED of $EXPECTED), the job's exit $RC, or no midpoint echoed ($ECHOED)"
