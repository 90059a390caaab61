#!/usr/bin/env bash
# Docker Compose, whichever this machine has: the v2 plugin (`docker compose`) or the
# standalone v1 (`docker-compose`). Arguments go through unchanged:
#   docker/compose.sh -f compose.yaml -f docker/compose.offline.yaml up --build
set -euo pipefail
if docker compose version >/dev/null 2>&1; then
    exec docker compose "$@"
elif command -v docker-compose >/dev/null 2>&1; then
    exec docker-compose "$@"
fi
echo "docker/compose.sh: neither 'docker compose' nor 'docker-compose' is installed" >&2
exit 127
