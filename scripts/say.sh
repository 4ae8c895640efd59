#!/usr/bin/env bash
# Send one surgeon command as text:  scripts/say.sh "move a bit closer"
# Prints the speech_override node's answer. Uses the caller's ROS_DOMAIN_ID.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
. scripts/setup_env.sh
exec python -m lapcam_nodes.say "$@"
