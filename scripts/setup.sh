#!/usr/bin/env bash
# Builds the Rust workspace (release) and installs the Python client with its [sb3],
# [compare] and [test] extras (the last brings [zoo], RL Zoo, for tests/test_zoo.py, and
# [mujoco] for the MuJoCo tests; and those of $CPGGYM_EXTRAS) into a virtualenv, editable.
# Idempotent: a warm run takes seconds.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/env.sh

echo "== cargo build --release (target: $CARGO_TARGET_DIR)"
cargo build --release --workspace --locked 2>&1 | grep -Ev '^\s+(Compiling|Downloaded|Downloading)' || { echo "cargo build failed" >&2; exit 1; }

source scripts/venv.sh
# CPGGYM_EXTRAS adds extras (scripts/test.sh: ray, for tests/test_ray.py).
EXTRAS="sb3,compare,test${CPGGYM_EXTRAS:+,$CPGGYM_EXTRAS}"
echo "== installing python-client[$EXTRAS]"
# uv fetches the large torch wheel several times faster than pip. The build backend is
# maturin: an install builds cpggym-server with cargo (the build above, so only a copy).
# The setuptools backend of earlier versions left its metadata in the tree, where it would
# shadow the installed distribution's (and hide the bundled server) for code run from here.
rm -rf python-client/cpggym.egg-info
# --reinstall-package: a venv cached from before the package carried the server (or from
# another checkout) holds an install uv would otherwise keep as it is.
"$CPGGYM_VENV/bin/uv" pip install -q --python "$PY" --reinstall-package cpggym -e "./python-client[$EXTRAS]"
# The editable install copied the server into the venv's scripts once; uv does not build
# it again when only Rust sources change, so that copy gives way to a link to the build
# above, which is always the current one (the client finds it as the bundled binary).
ln -sf "$CPGGYM_SERVER" "$CPGGYM_VENV/bin/cpggym-server"
ln -sf "$CARGO_TARGET_DIR/release/cpggym-ga" "$CPGGYM_VENV/bin/cpggym-ga" 2>/dev/null || true
echo "== ready: $CPGGYM_SERVER, $PY"
