#!/usr/bin/env bash
# The CUDA backend on a real GPU in one go (about 7 minutes): install, tests, benchmark table.
#
#   bash benchmarks/gpu.sh [RESULT_DIR]       # default: $OUT (the device tool's folder), else ./gpu-results
#
# 1. installs the package with its CUDA extra (pip install -e ".[cuda,test]"); on a machine
#    without a package index (the device tool's), it uses the NVIDIA image's numba-cuda and the
#    wheels in .whl/ instead, made beforehand on a connected machine with
#    `bash benchmarks/gpu.sh --fetch-wheels` (tomli-w for Python 3.12; carry .whl);
# 2. runs the CUDA tests on the device (NUMBA_ENABLE_CUDASIM=0: the gpu-marked tests too) and
#    the CPU kernel tests, log in RESULT_DIR/tests.log;
# 3. runs benchmarks/bench_gpu.py: agreement with the CPU backend, pairs per second at
#    10 242 nodes, time per step at levels (5, 3) by part, the reference run to t = 12
#    (timed for 120 s, the rest extrapolated), table in RESULT_DIR/gpu.md.
#
#   bash benchmarks/gpu.sh --dry-run [RESULT_DIR]   # on a CPU: the same steps on Numba's CUDA
#                                                   # simulator at tiny sizes (a check of the script)
# Exit status: that of the tests, else of the benchmark.
set -uo pipefail
cd "$(dirname "$0")/.."
py=${PYTHON:-python3}
sim=0 bench_args=(--run-budget 120) tests=(tests/test_cuda.py tests/test_kernels.py)
if [ "${1:-}" = "--dry-run" ]; then
    shift
    sim=1 bench_args=(--dry-run) tests=(tests/test_cuda.py -k "not cli and not real_compiler")
fi

if [ "${1:-}" = "--fetch-wheels" ]; then
    mkdir -p .whl
    grep -qx '/.whl/' .git/info/exclude 2>/dev/null || echo '/.whl/' >> "$(git rev-parse --git-common-dir)/info/exclude"
    exec "$py" -m pip download --no-deps --only-binary=:all: --python-version 3.12 \
        --implementation cp --platform manylinux2014_x86_64 -d .whl "tomli-w>=1.0"
fi

out=${1:-${OUT:-gpu-results}}
mkdir -p "$out"
exec > >(tee -a "$out/gpu.log") 2>&1          # everything below is also logged
export PYTHONUNBUFFERED=1 NUMBA_ENABLE_CUDASIM=$sim
echo "== $(date -u '+%F %T') UTC"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader 2>&1 | head -4
if [ "$sim" = 1 ]; then
    echo "== dry run: CUDA simulator, capswim from src/"
    export PYTHONPATH="$PWD/src${PYTHONPATH:+:$PYTHONPATH}"
elif [ -d .whl ]; then
    echo "== offline install: the image's numba-cuda, .whl/ wheels, capswim from src/"
    "$py" -m pip install -q --no-index --no-deps --no-compile --target /tmp/capswim-site .whl/*.whl \
        || exit 2
    export PYTHONPATH="$PWD/src:/tmp/capswim-site${PYTHONPATH:+:$PYTHONPATH}"
else
    echo "== pip install -e .[cuda,test]"
    if ! "$py" -m pip install -q --retries 0 --timeout 10 -e ".[cuda,test]"; then
        echo "== pip failed (no package index?): the installed numba-cuda, capswim from src/"
        export PYTHONPATH="$PWD/src${PYTHONPATH:+:$PYTHONPATH}"
    fi
fi
"$py" -c "import numba, numba_cuda, capswim; print('numba', numba.__version__, 'numba-cuda', \
numba_cuda.__version__, 'capswim', capswim.__file__)" || exit 2

echo "== tests on the device"
timeout 240 "$py" -m pytest -q -p no:cacheprovider -o addopts="-ra" "${tests[@]}" 2>&1 \
    | tee "$out/tests.log"
tests_rc=${PIPESTATUS[0]}

echo "== benchmark"
timeout 330 "$py" benchmarks/bench_gpu.py --out "$out/gpu.md" "${bench_args[@]}"
bench_rc=$?
echo "== done $(date -u '+%T') UTC: tests $tests_rc, benchmark $bench_rc"
[ "$tests_rc" -ne 0 ] && exit "$tests_rc"
exit "$bench_rc"
