#!/usr/bin/env bash
# The controller alone, in wall time, against a running arm driver (or any node set that
# publishes /joint_states, /camera/camera_info and /lapcam/tool_tip). Extra arguments are
# ROS arguments for the controller, e.g. -p command_interface:=position.
# Uses the caller's ROS_DOMAIN_ID, else that of your running stack, else the ROS default 0;
# localhost-only discovery unless changed.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
. scripts/setup_env.sh
. scripts/lib.sh
use_stack
echo "[lapcam] discovery ${ROS_AUTOMATIC_DISCOVERY_RANGE}"
# The cycle thread under SCHED_FIFO 50 where granted (root, CAP_SYS_NICE or an rtprio limit; the
# log and /diagnostics 'scheduling' say when not); -p realtime_priority:=0 after this overrides it.
exec python -m lapcam_nodes.ibvs_rcm_controller --ros-args --params-file config/robot.yaml \
  --params-file config/camera.yaml --params-file config/controller.yaml -p realtime_priority:=50 "$@"
