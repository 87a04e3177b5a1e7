#!/usr/bin/env bash
# One-time (idempotent) set-up of everything seed2scale needs on a fresh Debian machine:
#   - system packages: EGL + Mesa (headless rendering on CPU), ffmpeg (video encode/probe);
#   - libmujoco.so.3.17.0 from the pinned PyPI wheel, checked against its sha256, cached in
#     ${S2S_CACHE_DIR:-~/.cache/seed2scale} (outside target/, so clean builds never refetch) and
#     linked into .mujoco/lib where .cargo/config.toml points MUJOCO_DYNAMIC_LINK_DIR.
# A user who already has MuJoCo 3.17.0 may set MUJOCO_DYNAMIC_LINK_DIR instead; then no fetch.
#
# Options:
#   --test     also Debian's chromium (for the test that renders report.html headless), xvfb and
#              xdotool (for the test that types into the teleoperation window), and a
#              Python venv (${S2S_CACHE_DIR}/test-venv) with pyarrow, which the test suite
#              uses to check datasets independently of our own reader, and with the seed2scale
#              Python package built from python/ (maturin) and its test tools (gymnasium, pytest),
#              for scripts/test-python.sh;
#   --lerobot  also a Python 3.12 venv with lerobot[dataset,training]==0.6.1, the seed2scale
#              package and its LeRobot plugin (python/lerobot-plugin: --env.type=seed2scale), for
#              the opt-in tests that load our datasets with lerobot itself and train and evaluate
#              lerobot's ACT in our tasks (${S2S_CACHE_DIR}/lerobot-venv).
set -euo pipefail

repo_root=$(cd "$(dirname "$0")/.." && pwd)
cache_dir=${S2S_CACHE_DIR:-$HOME/.cache/seed2scale}
mujoco_version=3.17.0
wheel_sha256=d66928d86a2d1b601bbaa4dc11db50214d17d5301bb8afd84721313b67ff0874

log() { printf 'setup: %s\n' "$*" >&2; }

install_system_packages() {
    local missing=()
    for pkg in libegl1 libegl-mesa0 libgl1-mesa-dri ffmpeg "$@"; do
        dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
    done
    if [ ${#missing[@]} -eq 0 ]; then return; fi
    log "installing system packages: ${missing[*]}"
    local sudo=""
    if [ "$(id -u)" -ne 0 ]; then sudo="sudo"; fi
    $sudo apt-get update -q >/dev/null
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q --no-install-recommends "${missing[@]}" >/dev/null
}

fetch_mujoco() {
    local lib_dir="$cache_dir/mujoco-$mujoco_version/lib"
    if [ ! -f "$lib_dir/libmujoco.so.$mujoco_version" ]; then
        local tmp
        tmp=$(mktemp -d)
        log "fetching mujoco==$mujoco_version wheel from PyPI"
        python3 -m pip download -q --no-deps --only-binary :all: --python-version 3.11 \
            --platform manylinux_2_28_x86_64 "mujoco==$mujoco_version" -d "$tmp"
        local wheel
        wheel=$(ls "$tmp"/mujoco-*.whl)
        echo "$wheel_sha256  $wheel" | sha256sum -c --quiet - || {
            log "sha256 mismatch for $wheel; refusing to use it"; exit 1; }
        mkdir -p "$tmp/x" "$lib_dir"
        python3 -c 'import sys, zipfile; z = zipfile.ZipFile(sys.argv[1]); [z.extract(n, sys.argv[2]) for n in z.namelist() if n.startswith("mujoco/libmujoco.so") or n.startswith("mujoco/include/")]' "$wheel" "$tmp/x"
        cp "$tmp/x/mujoco/libmujoco.so.$mujoco_version" "$lib_dir/"
        rm -rf "$cache_dir/mujoco-$mujoco_version/include"
        cp -r "$tmp/x/mujoco/include" "$cache_dir/mujoco-$mujoco_version/include"
        rm -rf "$tmp"
    fi
    ln -sf "libmujoco.so.$mujoco_version" "$lib_dir/libmujoco.so"
    mkdir -p "$repo_root/.mujoco"
    ln -sfn "$lib_dir" "$repo_root/.mujoco/lib"
}

make_venv() {
    local dir=$1 python=$2
    shift 2
    if [ ! -x "$dir/bin/python" ]; then
        log "creating $dir"
        "$python" -m venv "$dir"
    fi
    if ! "$dir/bin/python" -c "import sys; sys.exit(0)" 2>/dev/null; then
        rm -rf "$dir"; "$python" -m venv "$dir"
    fi
    "$dir/bin/python" -m pip install -q --disable-pip-version-check "$@"
}

find_python312() {
    # A candidate must run (a pyenv shim for a version that is not selected exists but fails).
    for candidate in python3.12 "$HOME/.pyenv/versions/"3.12*/bin/python3.12 /usr/bin/python3.12; do
        local path
        path=$(command -v "$candidate" 2>/dev/null) || continue
        if "$path" -c 'import sys; sys.exit(sys.version_info < (3, 12))' >/dev/null 2>&1; then echo "$path"; return; fi
    done
    return 1
}

want_test=0
want_lerobot=0
for arg in "$@"; do
    case "$arg" in
        --test) want_test=1 ;;
        --lerobot) want_lerobot=1 ;;
        *) log "unknown option $arg"; exit 2 ;;
    esac
done

if [ "$want_test" = 1 ]; then
    # The browser test of report.html renders it in headless Chromium; the teleoperation
    # window's test runs it under a virtual X server and types into it.
    install_system_packages chromium xvfb xdotool
else
    install_system_packages
fi
if [ -n "${MUJOCO_DYNAMIC_LINK_DIR:-}" ]; then
    log "using MUJOCO_DYNAMIC_LINK_DIR=$MUJOCO_DYNAMIC_LINK_DIR"
else
    fetch_mujoco
fi
if [ "$want_test" = 1 ]; then
    make_venv "$cache_dir/test-venv" python3 "pyarrow>=15" "numpy>=1.24" "gymnasium>=1.1,<2" "pytest>=8" "maturin>=1.7,<2" "pygame>=2.5,<3"
    log "building the seed2scale Python package (python/) into $cache_dir/test-venv"
    PATH="$cache_dir/test-venv/bin:$PATH" "$cache_dir/test-venv/bin/python" -m pip install -q --disable-pip-version-check --no-build-isolation --force-reinstall --no-deps "$repo_root/python"
fi
if [ "$want_lerobot" = 1 ]; then
    python312=$(find_python312) || { log "lerobot 0.6.1 needs Python >= 3.12 and none was found"; exit 1; }
    make_venv "$cache_dir/lerobot-venv" "$python312" "lerobot[dataset,training]==0.6.1"
    log "building the seed2scale Python package and its LeRobot plugin into $cache_dir/lerobot-venv"
    "$cache_dir/lerobot-venv/bin/python" -m pip install -q --disable-pip-version-check --force-reinstall --no-deps "$repo_root/python" "$repo_root/python/lerobot-plugin"
fi
log "ok"
