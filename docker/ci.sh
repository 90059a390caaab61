#!/usr/bin/env bash
# CI's compose step, for a machine with Docker but no container registry: the offline base
# image (debootstrap, skipped when it exists), the wheels (skipped when current), the image
# build and the compose smoke test (tests/compose/smoke.py). Prints how long each part took.
#
#   docker/ci.sh                 (as root: debootstrap and the smoke test's SIGKILL need it)
#
# PYTHON: the Python 3.11 with the project installed (default .venv/bin/python, as dev.py makes).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-.venv/bin/python}
IMAGE=${USV_IMAGE:-usv-ng:latest}
export USV_IMAGE=$IMAGE

t=$SECONDS
docker/build-offline-base.sh
echo "compose CI: base image $((SECONDS - t)) s"
t=$SECONDS
PYTHON=$PYTHON docker/download-wheels.sh
echo "compose CI: wheels $((SECONDS - t)) s"
t=$SECONDS
LOG=$(mktemp)
trap 'rm -f "$LOG"' EXIT
if ! docker/compose.sh -f compose.yaml -f docker/compose.offline.yaml build >"$LOG" 2>&1; then
    tail -40 "$LOG"
    exit 1
fi
echo "compose CI: image build $((SECONDS - t)) s ($(docker image inspect "$IMAGE" --format '{{.Size}}' | awk '{printf "%.0f MB", $1/1e6}'))"
# Earlier builds of the image, left untagged by this one (the deps stage's cache is kept).
docker image prune --force --filter label=org.opencontainers.image.title=usv-ng >/dev/null
t=$SECONDS
"$PYTHON" tests/compose/smoke.py --no-build
echo "compose CI: smoke test $((SECONDS - t)) s"
