#!/usr/bin/env bash
# Set up the environment (skipped when nothing changed) and run the test suite.
# Extra arguments go to pytest, e.g. scripts/test.sh -k safety -x
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
. scripts/setup_env.sh
exec python -m pytest -q "$@"
