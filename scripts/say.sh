#!/usr/bin/env bash
# Send one surgeon command as text:  scripts/say.sh "move a bit closer"
# Prints the speech_override node's answer. Talks to your running stack (scripts/sim_stack.sh,
# scripts/replay.sh --stack) unless you set ROS_DOMAIN_ID yourself.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
. scripts/setup_env.sh
. scripts/lib.sh
use_stack
exec python -m lapcam_nodes.say "$@"
