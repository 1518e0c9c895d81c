#!/usr/bin/env bash
# A whole short lease in one call: the solo measurements, then the training grid for what is left of
# CALL_S seconds (default 560), evaluated at the end (--final); the archives of both come back.
set -uo pipefail
CALL_S="${CALL_S:-560}"
bash benchmarks/gpu_session/measure.sh
left=$(( CALL_S - SECONDS - 90 ))  # 90 s: start-up of the runs, evaluation and the archive
echo "training grid: $left s"
[ "$left" -gt 60 ] && bash benchmarks/gpu_session/train_grid.sh "$left" --final
