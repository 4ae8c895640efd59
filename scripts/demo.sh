#!/usr/bin/env bash
# One command: set up the environment, run the full stack on the simulator (reactive IBVS
# baseline keeping the instrument tip centred), record the run, and print the paper's
# metrics from the recording.   scripts/demo.sh [--duration 60] [--scenario sweep] [--seed 0] [--small]
# LAPCAM_DEMO_BENCHMARK=benchmarks/demo.txt scripts/demo.sh  also writes the metrics table there,
# with a header saying how, when, on what and at which commit it was measured.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
. scripts/setup_env.sh
OUT="${LAPCAM_OUT:-$ROOT/out}/demo-$(date +%Y%m%d-%H%M%S)"
mkdir -p "$OUT"
echo "[lapcam] demo output in $OUT"
LAPCAM_LOGDIR="$OUT/logs" && mkdir -p "$LAPCAM_LOGDIR" && export LAPCAM_LOGDIR
# the controller's cycle under SCHED_FIFO 50 where granted (LAPCAM_CONTROLLER_PRIORITY=0: normal)
LAPCAM_CONTROLLER_PRIORITY="${LAPCAM_CONTROLLER_PRIORITY:-50}" scripts/sim_stack.sh --record "$OUT/bag" "$@"
python -m offline.report "$OUT/bag" --label baseline --out "$OUT/report"
if [[ -n "${LAPCAM_DEMO_BENCHMARK:-}" ]]; then
  # uncommitted changes other than the file about to be written
  DIRTY=$(git status --porcelain --untracked-files=no 2>/dev/null | grep -v " ${LAPCAM_DEMO_BENCHMARK#"$ROOT"/}\$" || true)
  {
    echo "# scripts/demo.sh $* (default: 60 s sweep, 640x480; DDS stack on simulated time); $(date -u +%Y-%m-%dT%H:%M:%SZ)"
    echo "# git $(git rev-parse --short HEAD 2>/dev/null || echo unknown)$([ -n "$DIRTY" ] && echo ' + uncommitted changes'), nproc $(nproc), load average $(cut -d' ' -f1-3 /proc/loadavg) at the end"
    cat "$OUT/report/metrics.txt"
  } > "$LAPCAM_DEMO_BENCHMARK"
  echo "[lapcam] metrics written to $LAPCAM_DEMO_BENCHMARK"
fi
python -m offline.demo_check "$OUT/report/metrics.json"
