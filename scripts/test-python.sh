#!/usr/bin/env bash
# The Python package's tests (python/tests), in the venv `scripts/setup.sh --test` made and
# installed the package into. Run from anywhere.
set -euo pipefail
repo_root=$(cd "$(dirname "$0")/.." && pwd)
venv=${S2S_CACHE_DIR:-$HOME/.cache/seed2scale}/test-venv
if [ ! -x "$venv/bin/pytest" ]; then
    echo "test-python: $venv has no pytest; run ./scripts/setup.sh --test first" >&2
    exit 2
fi
# Not `python -m pytest`: that would put the source tree's seed2scale/ (without the built
# extension) ahead of the installed package.
# The tests drive the `s2s` binary that `cargo test --workspace` (or `cargo build`) built.
export S2S_BIN=${S2S_BIN:-${CARGO_TARGET_DIR:-$repo_root/target}/debug/s2s}
cd "$repo_root/python/tests"
exec "$venv/bin/pytest" -q -p no:cacheprovider "$@" .
