#!/usr/bin/env bash
# Solo measurements first (nothing else on the GPU), the CUDA tests, then stl_bench for BENCH_MIN minutes.
set -uo pipefail
source .dsite/env.sh
export OMP_NUM_THREADS=1 GO1_STL_COMMIT="${GO1_STL_COMMIT:-unknown}" MUJOCO_GL=egl
R=logs/gpu_session/measure
mkdir -p "$R"
# one archive comes back (at most 8 files do), also when the call is cut off
trap 'tar czf "$OUT/measure.tgz" --exclude="*.pt" --exclude="*.npz" --exclude="events.out*" "$R" logs/stl_bench_protocol logs/stl_bench_sweeps 2>/dev/null' EXIT
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$R/gpu.txt"
timeout 300 python3 benchmarks/train_throughput.py --out "$R" 2>&1 | tee "$R/train_throughput.log"
timeout 120 python3 benchmarks/pbrl_throughput.py --device cuda:0 --out "$R" 2>&1 | tail -30 | tee "$R/pbrl_throughput.log"
timeout 150 python3 -m pytest -q -p no:cacheprovider tests/sim/test_env_cuda.py tests/pbrl/test_stl.py -k "cuda" \
  2>&1 | tail -15 | tee "$R/pytest_cuda.log"
# stl_bench gets what is left of ~9 minutes (its runs stop themselves, save, and are resumable)
BENCH_MIN="${BENCH_MIN:-$(python3 -c "print(max(1.0, (540 - $SECONDS) / 60 - 0.8))")}"
echo "stl_bench: $BENCH_MIN min"
python3 benchmarks/bench_protocol.py --budget-min "$BENCH_MIN" --device cuda --out logs/stl_bench_protocol \
  > "$R/bench_grid.log" 2>&1 &
grid=$!
python3 benchmarks/bench_protocol.py --sweep issue8-main --budget-min "$BENCH_MIN" --device cuda \
  > "$R/bench_sweep.log" 2>&1
wait $grid
tail -25 "$R/bench_grid.log" "$R/bench_sweep.log"
