#!/usr/bin/env bash
# Build the base image for machines that reach no container registry: a minimal Debian
# bookworm made by debootstrap from Debian's package mirror, with its python3 (3.11, the ABI
# of the host's cp311 wheels), imported into Docker as ${USV_BASE_IMAGE:-usv-ng-base:bookworm}.
# With internet access you need none of this: the Dockerfile's default base is python:3.11-slim.
#
#   sudo docker/build-offline-base.sh [--force]
#
# Skips all work when the image exists (unless --force). Downloaded .debs are kept in
# ${USV_DEBOOTSTRAP_CACHE:-~/.cache/usv-ng/debootstrap}, so a rebuild downloads nothing.
# Environment: USV_DEBIAN_MIRROR (default http://deb.debian.org/debian).
set -euo pipefail

IMAGE=${USV_BASE_IMAGE:-usv-ng-base:bookworm}
MIRROR=${USV_DEBIAN_MIRROR:-http://deb.debian.org/debian}
CACHE=${USV_DEBOOTSTRAP_CACHE:-$HOME/.cache/usv-ng/debootstrap}
# python3-venv: `python3 -m venv` (the Dockerfile's builder stage); passwd: useradd.
PACKAGES=python3,python3-venv,passwd

if [[ "${1:-}" != "--force" ]] && docker image inspect "$IMAGE" >/dev/null 2>&1; then
    echo "base image $IMAGE exists; skipping debootstrap (--force rebuilds)"
    exit 0
fi
if [[ $EUID -ne 0 ]]; then
    echo "debootstrap needs root: run this script with sudo" >&2
    exit 1
fi
if ! command -v debootstrap >/dev/null; then
    echo "installing debootstrap from Debian's packages"
    apt-get install -y -q debootstrap >/dev/null || {
        apt-get update -q >/dev/null && apt-get install -y -q debootstrap >/dev/null; }
fi

mkdir -p "$CACHE"
ROOTFS=$(mktemp -d /tmp/usv-rootfs.XXXXXX)
trap 'rm -rf "$ROOTFS"' EXIT

echo "debootstrap bookworm (minbase + $PACKAGES) from $MIRROR"
debootstrap --variant=minbase --include="$PACKAGES" --cache-dir="$CACHE" \
    bookworm "$ROOTFS" "$MIRROR" >"$ROOTFS.log" 2>&1 || {
    tail -20 "$ROOTFS.log" >&2; exit 1; }
rm -f "$ROOTFS.log"

# What an image needs no copy of: package lists and caches, docs, man pages, locales.
rm -rf "$ROOTFS"/var/lib/apt/lists/* "$ROOTFS"/var/cache/apt/* "$ROOTFS"/var/cache/debconf/*-old \
    "$ROOTFS"/usr/share/doc/* "$ROOTFS"/usr/share/man/* "$ROOTFS"/usr/share/info/* \
    "$ROOTFS"/var/log/*.log "$ROOTFS"/var/log/apt/*
find "$ROOTFS"/usr/share/locale -mindepth 1 -maxdepth 1 ! -name 'locale.alias' -exec rm -rf {} +
# The mirror the image's apt uses if someone runs it; the host's apt proxy settings stay out.
echo "deb $MIRROR bookworm main" >"$ROOTFS"/etc/apt/sources.list

echo "importing as $IMAGE"
tar -C "$ROOTFS" --numeric-owner -c . | docker import \
    --change 'ENV LANG=C.UTF-8' \
    --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    --change 'CMD ["python3"]' \
    --message "debootstrap bookworm minbase + $PACKAGES" - "$IMAGE" >/dev/null
docker image inspect "$IMAGE" --format "$IMAGE: {{.Size}} bytes"
