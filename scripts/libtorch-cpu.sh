#!/usr/bin/env bash
# Assembles a CPU-only libtorch 2.9.0 (the version burn 0.22's `tch` backend, through tch 0.22,
# is built against) from PyPI wheels, for `--features s2s-policy/tch` (BENCHMARKS.md, "LibTorch").
#
#   scripts/libtorch-cpu.sh [DIR]        (default DIR: ~/.cache/seed2scale/libtorch-2.9.0-cpu)
#
# then build and run with
#   export LIBTORCH=DIR LIBTORCH_CXX11_ABI=1 LD_LIBRARY_PATH=DIR/lib
#   cargo build --release -p s2s-bench --features s2s-policy/tch
#
# Where pytorch.org's own CPU libtorch zip can be downloaded, use that instead (LIBTORCH=its
# directory). PyPI's Linux wheel is the CUDA build: this keeps its CPU libraries (libtorch_cpu,
# libc10, its libgomp), the two small CUDA runtime libraries libtorch_cpu is linked against
# (its profiler's; nothing calls them without a GPU), and replaces libtorch.so, which in that
# wheel only pulls in libtorch_cuda, by an empty library. About 0.9 GB downloaded, 0.5 GB kept.
set -euo pipefail
dir=${1:-$HOME/.cache/seed2scale/libtorch-2.9.0-cpu}
if [ -f "$dir/lib/libtorch_cpu.so" ] && [ -f "$dir/build-version" ]; then
    echo "libtorch-cpu: $dir is already assembled"
    exit 0
fi
if [ -e "$dir" ]; then
    echo "libtorch-cpu: $dir exists and is not an assembled libtorch; give a new directory" >&2
    exit 2
fi
python=${PYTHON:-python3}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$python" -m pip download --quiet --no-deps --only-binary :all: --python-version 3.11 \
    torch==2.9.0 nvidia-cuda-runtime-cu12==12.8.90 nvidia-cuda-cupti-cu12==12.8.90 -d "$work"
mkdir -p "$work/x"
for wheel in "$work"/*.whl; do
    unzip -q -o "$wheel" 'torch/lib/*' 'torch/include/*' 'nvidia/*/lib/*' -d "$work/x" 2>/dev/null || true
done
for lib in torch/lib/libtorch_cpu.so torch/lib/libc10.so torch/lib/libgomp.so.1 \
    nvidia/cuda_runtime/lib/libcudart.so.12 nvidia/cuda_cupti/lib/libcupti.so.12; do
    [ -f "$work/x/$lib" ] || { echo "libtorch-cpu: $lib is missing from the wheels" >&2; exit 1; }
done
# Assembled beside DIR, then renamed into place: an interrupted run leaves no half-made DIR.
mkdir -p "$(dirname "$dir")"
partial=$(mktemp -d "$dir.partial.XXXXXX")
mkdir "$partial/lib"
mv "$work/x/torch/include" "$partial/include"
cp "$work/x/torch/lib/libtorch_cpu.so" "$work/x/torch/lib/libc10.so" "$work/x/torch/lib/libgomp.so.1" \
    "$work/x/nvidia/cuda_runtime/lib/libcudart.so.12" "$work/x/nvidia/cuda_cupti/lib/libcupti.so.12" "$partial/lib/"
echo "" | ${CC:-cc} -shared -x c - -o "$partial/lib/libtorch.so"
echo "2.9.0+cpu" > "$partial/build-version"
mv "$partial" "$dir"
echo "libtorch-cpu: $dir"
