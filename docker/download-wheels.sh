#!/usr/bin/env bash
# Fetch (and, for source-only packages, build) the wheels of every dependency in
# pyproject.toml into docker/wheels/, for an image build that reaches no package index:
# docker/compose.offline.yaml installs from this folder with `pip --no-index`.
#
#   docker/download-wheels.sh            (PYTHON: a CPython 3.11 on Linux x86_64; default python3)
#
# Wheels must match the image's Python (3.11, glibc >= 2.36 in Debian bookworm): the host's
# python3 must be 3.11. The wheels are made once per dependency list in
# ${USV_WHEEL_CACHE:-~/.cache/usv-ng/wheels} and copied from there byte for byte, so a fresh
# clone gets identical files and Docker's layer cache keeps the installed dependencies (a wheel
# built from a source package differs in every build).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
OUT=docker/wheels
CACHE=${USV_WHEEL_CACHE:-$HOME/.cache/usv-ng/wheels}

"$PYTHON" - <<'PY'
import sys
if sys.version_info[:2] != (3, 11):
    sys.exit(f"download-wheels: {sys.executable} is Python {sys.version.split()[0]}; the image "
             "runs 3.11, so its wheels must come from a 3.11 (set PYTHON=)")
PY
REQS=$("$PYTHON" -c 'import tomllib; d = tomllib.load(open("pyproject.toml", "rb"))
print("\n".join(d["project"]["dependencies"]))')
# setuptools and wheel: what pip needs to build a source-only package inside the image.
WANT=$(printf '%s\nsetuptools>=68\nwheel\n' "$REQS")
current() { [[ -f "$1/.stamp" ]] && [[ "$(cat "$1/.stamp")" == "$WANT" ]]; }

if current "$OUT"; then
    echo "wheels in $OUT are up to date with pyproject.toml"
    exit 0
fi
if ! current "$CACHE"; then
    mkdir -p "$CACHE"
    rm -f "$CACHE"/*.whl "$CACHE/.stamp"
    REQFILE=$(mktemp)
    trap 'rm -f "$REQFILE"' EXIT
    echo "$WANT" >"$REQFILE"
    echo "downloading wheels for $(echo "$REQS" | wc -l) dependencies into $CACHE"
    "$PYTHON" -m pip wheel --quiet --disable-pip-version-check --wheel-dir "$CACHE" -r "$REQFILE"
    echo "$WANT" >"$CACHE/.stamp"
fi
rm -f "$OUT"/*.whl "$OUT/.stamp"
cp -p "$CACHE"/*.whl "$CACHE/.stamp" "$OUT"/
echo "wheels: $(ls "$OUT"/*.whl | wc -l) in $OUT ($(du -sh "$OUT" | cut -f1)), from $CACHE"
