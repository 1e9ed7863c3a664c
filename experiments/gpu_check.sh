#!/usr/bin/env bash
# The GPU check, in one go (about 10 minutes on one GPU): installs the CUDA extra, checks that JAX sees a GPU,
# runs the tests that exercise the jit-compiled step functions on it, and benchmarks at GPU sizes.
#
#   experiments/gpu_check.sh [OUT]        (default OUT: runs/gpu_check; `make gpu-check` runs it)
#   WHEELS=DIR experiments/gpu_check.sh   install the CUDA extra from wheels in DIR (a machine with no network)
#
# Writes into OUT: devices.json (what JAX sees), tests.log, bench_env.json (MJX-Warp worlds, usb, batches
# 1024 and 4096 at 128 px), bench_bc.json (the paper preset's ViTaL-BC step), bench_rl.json (the paper
# preset's residual and RLPD updates), one .log per step, and summary.txt (each step's exit status). A step
# that fails is recorded and the next one still runs; the script exits non-zero if any failed.
# Untested: no GPU has been lent to this project yet (README, "Devices: one mesh, one code path").
set -euo pipefail

cd "$(dirname "$0")/.."
OUT=${1:-runs/gpu_check}
PY=.venv/bin/python
STEP_TIMEOUT=${STEP_TIMEOUT:-180}  # seconds a step may take; the five steps fit 10 minutes with room
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
: > "$OUT/summary.txt"
echo "gpu_check: writing $OUT"

make --no-print-directory install
if [[ -n "${WHEELS:-}" ]]; then
    $PY -m pip install -q --no-index --find-links "$WHEELS" -e ".[cuda]"
else
    $PY -m pip install -q -e ".[cuda]"
fi

failed=0
step() {  # step NAME COMMAND...: runs COMMAND under the step timeout, logs it, records its exit status
    local name=$1 status=0
    shift
    echo "== $name: $*"
    timeout "$STEP_TIMEOUT" "$@" > "$OUT/$name.log" 2>&1 || status=$?
    echo "$name exit $status" | tee -a "$OUT/summary.txt"
    tail -n 5 "$OUT/$name.log"
    if [[ $status -ne 0 ]]; then failed=1; fi
}

# No GPU, no point in the rest: the check fails here, saying what JAX found.
$PY - "$OUT/devices.json" <<'EOF'
import json, sys
import jax
devices = [{"id": d.id, "platform": d.platform, "kind": d.device_kind} for d in jax.devices()]
json.dump({"jax": jax.__version__, "backend": jax.default_backend(), "devices": devices}, open(sys.argv[1], "w"),
          indent=1)
print(json.dumps(devices))
if jax.default_backend() != "gpu":
    sys.exit(f"JAX's backend is {jax.default_backend()!r}, not 'gpu': is the cuda extra installed and a GPU visible?")
EOF

# The jit-compiled steps on the GPU: the RL update and n-step targets, the BC update and resume, the networks,
# the env step. Left out: the tests that force CPU host devices or start CPU processes (the mesh tests).
step tests $PY -m pytest -q -x --durations=20 -p no:cacheprovider tests/test_rl.py tests/test_models.py \
    tests/test_bc.py tests/test_env.py -k "not host_devices and not processes"
step bench_env $PY experiments/bench_env.py --task usb --impls warp --batches 1024 4096 --resolutions 128 \
    --steps 20 --json "$OUT/bench_env.json"
step bench_bc $PY experiments/bench_bc.py --presets paper --methods vital_bc --steps 2 20 --json "$OUT/bench_bc.json"
step bench_rl $PY experiments/bench_rl.py --presets paper --methods vital rlpd --json "$OUT/bench_rl.json"

echo "gpu_check: wrote $OUT (summary.txt: each step's exit status)"
exit $failed
