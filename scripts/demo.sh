#!/usr/bin/env bash
# One command: set up the environment, run the full stack on the simulator (reactive IBVS
# baseline keeping the instrument tip centred), record the run, and print the paper's
# metrics from the recording.   scripts/demo.sh [--duration 60] [--scenario sweep] [--seed 0] [--small]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
. scripts/setup_env.sh
OUT="${LAPCAM_OUT:-$ROOT/out}/demo-$(date +%Y%m%d-%H%M%S)"
mkdir -p "$OUT"
echo "[lapcam] demo output in $OUT"
LAPCAM_LOGDIR="$OUT/logs" && mkdir -p "$LAPCAM_LOGDIR" && export LAPCAM_LOGDIR
scripts/sim_stack.sh --record "$OUT/bag" "$@"
python -m offline.report "$OUT/bag" --label baseline --out "$OUT/report"
python -m offline.demo_check "$OUT/report/metrics.json"
