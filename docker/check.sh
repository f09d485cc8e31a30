#!/usr/bin/env bash
# Build the image and run `reproduce-all --profile quick` in it, for real, on a
# machine without a registry: a Debian base image is made with debootstrap and
# the torch CPU wheel is handed to the build, so no image is pulled from a registry.
#
# Usage: docker/check.sh [--torch-wheel FILE] [--dry-run] [OUT]
#   OUT            the container's work folder runs/ (default /tmp/artifact-docker-results); its
#                  outputs land in OUT/reproduce/quick and are compared with the committed results/quick
#   --torch-wheel  the torch 2.13.0 CPU wheel for Python 3.11 (or set TORCH_WHEEL); without
#                  one, `pip download` fetches it, from TORCH_INDEX (default: the PyTorch
#                  CPU index) and pip's own configuration (e.g. a local find-links folder)
#   --dry-run      run the stages that need no Docker engine (apt mirror, certificates,
#                  torch wheel) and print the docker commands instead of running them
# Each stage says what it does; a failing command is reported with its line and stage.
set -Eeuo pipefail
cd "$(dirname "$0")/.."

TORCH_VERSION=2.13.0
IMAGE_PYTHON=3.11  # the image's Python (python:3.11-slim-bookworm, or Debian bookworm's python3)
out=/tmp/artifact-docker-results
wheel=${TORCH_WHEEL:-}
dry_run=0
stage="arguments"
logs=$(mktemp -d)
log=""
dl=""
rootfs=""

# Temporary folders go on any exit; the stage logs stay when a stage failed (on_error names them).
cleanup() {
    local rc=$?
    rm -rf "$dl" "$rootfs"
    if [ "$rc" = 0 ]; then rm -rf "$logs"; else rmdir "$logs" 2>/dev/null || true; fi
}
trap cleanup EXIT

on_error() {
    local rc=$1 line=$2 cmd=$3
    echo "docker/check.sh: FAILED at line $line, stage '$stage' (exit $rc): $cmd" >&2
    # A quiet command's output went to its stage log: show its end.
    if [ -n "$log" ] && [ -s "$log" ]; then
        echo "--- last lines of its output ($log):" >&2
        tail -n 20 "$log" >&2
    fi
    exit "$rc"
}
trap 'on_error $? $LINENO "$BASH_COMMAND"' ERR

usage() { awk 'NR > 1 && !/^#/ { exit } NR > 1 { sub(/^# ?/, ""); print }' "$0"; }

while [ $# -gt 0 ]; do
    case $1 in
        --torch-wheel) [ $# -ge 2 ] || { echo "error: --torch-wheel needs a file" >&2; exit 2; }
                       wheel=$2; shift 2 ;;
        --torch-wheel=*) wheel=${1#*=}; shift ;;
        --dry-run) dry_run=1; shift ;;
        -h|--help) usage; exit 0 ;;
        -*) echo "error: unknown option $1 (see --help)" >&2; exit 2 ;;
        *) out=$1; shift ;;
    esac
done
if [ -n "$wheel" ] && [ ! -f "$wheel" ]; then
    echo "error: torch wheel not found: $wheel" >&2
    exit 2
fi

step() { stage=$1; log="$logs/${1// /-}.log"; echo "== $1" >&2; }
# Run a docker command, or only print it under --dry-run.
run() { if [ "$dry_run" = 1 ]; then echo "would run: $*" >&2; else "$@"; fi; }

# The first Debian mirror of the apt sources under $1 (default /etc/apt), one-line
# (sources.list, *.list) or deb822 (*.sources) format; any of these files may be missing.
apt_mirror() {
    local root=${1:-/etc/apt} files=() f
    for f in "$root/sources.list" "$root"/sources.list.d/*.list "$root"/sources.list.d/*.sources; do
        if [ -f "$f" ]; then files+=("$f"); fi
    done
    [ ${#files[@]} -gt 0 ] || return 0
    { grep -hE '^[[:space:]]*(URIs:|deb[[:space:]])' "${files[@]}" || true; } \
        | { grep -oE 'https?://[^[:space:]]+' || true; } | { grep -v security || true; } | head -n 1
}

step "docker engine"
if [ "$dry_run" = 1 ]; then
    echo "skipped (--dry-run)" >&2
elif ! docker info >/dev/null 2>&1; then
    if ! command -v dockerd >/dev/null; then
        apt-get update -qq >"$log" 2>&1
        apt-get install -y -qq docker.io debootstrap >>"$log" 2>&1
    fi
    (dockerd --storage-driver vfs --iptables=false --bridge=none >"$logs/dockerd.log" 2>&1 &)
    for _ in $(seq 60); do docker info >/dev/null 2>&1 && break; sleep 1; done
    if ! docker info >/dev/null 2>&1; then
        echo "docker/check.sh: the Docker engine did not start in 60 s; its log ($logs/dockerd.log) ends:" >&2
        tail -n 20 "$logs/dockerd.log" >&2
        exit 1
    fi
fi

step "base image"
mirror=$(apt_mirror /etc/apt)
mirror=${mirror:-http://deb.debian.org/debian}
echo "Debian mirror: $mirror" >&2
if [ "$dry_run" = 1 ] || ! docker image inspect local/debian:bookworm >/dev/null 2>&1; then
    if [ "$dry_run" = 1 ]; then
        echo "would run: debootstrap --variant=minbase bookworm ROOTFS $mirror; docker import ROOTFS local/debian:bookworm" >&2
    else
        if ! command -v debootstrap >/dev/null; then
            apt-get update -qq >"$log" 2>&1
            apt-get install -y -qq debootstrap >>"$log" 2>&1
        fi
        rootfs=$(mktemp -d)
        debootstrap --variant=minbase bookworm "$rootfs" "$mirror" >>"$log" 2>&1
        tar -C "$rootfs" -c . | docker import - local/debian:bookworm >/dev/null
        rm -rf "$rootfs"
        rootfs=""
    fi
fi

step "certificates"
# This machine's CA bundle (its network may re-sign TLS), for pip inside the build.
mkdir -p docker/certs
if [ -f /etc/ssl/certs/ca-certificates.crt ]; then
    cp /etc/ssl/certs/ca-certificates.crt docker/certs/
    echo "CA bundle: /etc/ssl/certs/ca-certificates.crt" >&2
else
    echo "no /etc/ssl/certs/ca-certificates.crt: the image keeps its own CA certificates" >&2
fi

step "torch wheel"
mkdir -p docker/wheels
if [ -z "$wheel" ]; then
    index=${TORCH_INDEX-https://download.pytorch.org/whl/cpu}
    echo "fetching torch $TORCH_VERSION for Python $IMAGE_PYTHON with pip download${index:+ (extra index $index)}" >&2
    dl=$(mktemp -d)
    ${PYTHON:-python3} -m pip download "torch==$TORCH_VERSION" --no-deps --only-binary=:all: \
        --python-version "$IMAGE_PYTHON" --implementation cp --platform "manylinux_2_28_$(uname -m)" \
        ${index:+--extra-index-url "$index"} -d "$dl" >"$log" 2>&1
    wheel=$(ls "$dl"/torch-*.whl)
fi
case $(basename "$wheel") in
    torch-"$TORCH_VERSION"+cpu-*.whl) ;;
    *) echo "error: $wheel is not the torch $TORCH_VERSION CPU wheel (torch-$TORCH_VERSION+cpu-*.whl): a CUDA" \
            "build would make the image several GB; pass --torch-wheel or set TORCH_INDEX to the PyTorch CPU index" >&2
       exit 2 ;;
esac
cp "$wheel" docker/wheels/
echo "torch wheel: $wheel" >&2

step "image build"
run docker build --network host --build-arg BASE_IMAGE=local/debian:bookworm --build-arg TORCH_INDEX= \
    --build-arg CODE_VERSION="$(git rev-parse HEAD 2>/dev/null || echo unknown)" -t artifact .

step "quick profile in the container"
[ "$dry_run" = 1 ] || mkdir -p "$out"
# The committed results/ is the reference, mounted read-only; the container computes every step into
# its work folder runs/reproduce/quick (here $out/reproduce/quick) and compares the two: exit 1 when
# they differ beyond the tolerance, which ends this script at this stage.
run docker run --rm --network host -v "$PWD/results:/artifact/results:ro" -v "$out:/artifact/runs" \
    artifact reproduce-all --profile quick

step "results"
if [ "$dry_run" = 1 ]; then
    echo "dry run done: the stages above that need no engine passed" >&2
    exit 0
fi
for f in "$out/reproduce/quick/REPORT.md" "$out/reproduce/quick/tables/table1_collision_gain.csv"; do
    [ -s "$f" ] || { echo "docker/check.sh: the container wrote no $f" >&2; exit 1; }
done
echo "docker check passed: the container's quick profile ($out/reproduce/quick) reproduces results/quick"
