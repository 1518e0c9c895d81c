#!/usr/bin/env bash
# Solo measurements first (nothing else on the GPU), then stl_bench for BENCH_MIN minutes.
set -uo pipefail
source .dsite/env.sh
export OMP_NUM_THREADS=1 GO1_STL_COMMIT="${GO1_STL_COMMIT:-unknown}" MUJOCO_GL=egl
mkdir -p "$OUT/res"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$OUT/res/gpu.txt"
timeout 300 python3 benchmarks/train_throughput.py --out "$OUT/res" 2>&1 | tee "$OUT/res/train_throughput.log"
timeout 120 python3 benchmarks/pbrl_throughput.py --device cuda:0 --out "$OUT/res" 2>&1 | tail -30 | tee "$OUT/res/pbrl_throughput.log"
BENCH_MIN="${BENCH_MIN:-4}"
python3 benchmarks/bench_protocol.py --budget-min "$BENCH_MIN" --device cuda --out logs/stl_bench_protocol \
  > "$OUT/res/bench_grid.log" 2>&1 &
grid=$!
python3 benchmarks/bench_protocol.py --sweep issue8-main --budget-min "$BENCH_MIN" --device cuda \
  > "$OUT/res/bench_sweep.log" 2>&1
wait $grid
tail -25 "$OUT/res/bench_grid.log" "$OUT/res/bench_sweep.log"
tar czf "$OUT/bench.tgz" --exclude='*.pt' --exclude='events.out*' logs/stl_bench_protocol logs/stl_bench_sweeps 2>/dev/null
ls -la "$OUT" "$OUT/res"
