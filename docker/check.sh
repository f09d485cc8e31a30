#!/usr/bin/env bash
# Build the image and run `reproduce-all --profile quick` in it, for real, on a
# machine without a registry: a Debian base image is made with debootstrap and
# the torch CPU wheel is taken from the local disk. Usage: docker/check.sh [OUT]
# (OUT: where the container's results land; default /tmp/artifact-docker-results).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-/tmp/artifact-docker-results}

if ! docker info >/dev/null 2>&1; then
    if ! command -v dockerd >/dev/null; then
        apt-get update -qq && apt-get install -y -qq docker.io debootstrap >/dev/null
    fi
    (dockerd --storage-driver vfs --iptables=false --bridge=none >/tmp/dockerd.log 2>&1 &)
    for _ in $(seq 60); do docker info >/dev/null 2>&1 && break; sleep 1; done
fi

if ! docker image inspect local/debian:bookworm >/dev/null 2>&1; then
    command -v debootstrap >/dev/null || { apt-get update -qq && apt-get install -y -qq debootstrap >/dev/null; }
    mirror=$(grep -hE '^(URIs:|deb )' /etc/apt/sources.list.d/* /etc/apt/sources.list 2>/dev/null \
             | grep -oE 'https?://[^ ]+' | grep -v security | head -n1)
    rootfs=$(mktemp -d)
    debootstrap --variant=minbase bookworm "$rootfs" "${mirror:-http://deb.debian.org/debian}" >/dev/null
    tar -C "$rootfs" -c . | docker import - local/debian:bookworm >/dev/null
    rm -rf "$rootfs"
fi

# This machine's CA bundle (its network re-signs TLS), for pip inside the build.
mkdir -p docker/certs
[ -f /etc/ssl/certs/ca-certificates.crt ] && cp /etc/ssl/certs/ca-certificates.crt docker/certs/

# The torch CPU wheel from this machine's disk, if there is one (else the image fetches it).
mkdir -p docker/wheels
for w in /opt/wheels/torch-2.13.0+cpu-*.whl; do [ -f "$w" ] && cp -n "$w" docker/wheels/; done

docker build --network host --build-arg BASE_IMAGE=local/debian:bookworm --build-arg TORCH_INDEX= \
    --build-arg CODE_VERSION="$(git rev-parse HEAD 2>/dev/null || echo unknown)" -t artifact .
mkdir -p "$out"
docker run --rm --network host -v "$out:/artifact/results" artifact reproduce-all --profile quick
test -s "$out/quick/REPORT.md" && test -s "$out/quick/tables/table1_collision_gain.csv"
echo "docker check passed: $out/quick/REPORT.md"
