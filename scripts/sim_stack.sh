#!/usr/bin/env bash
# The whole stack on the simulator, all on simulated time: sim -> camera_stream -> tool_tracker ->
# ibvs_rcm_controller, with speech_override (scripts/say.sh) and lens_cleaning_supervisor.
# Extra "-p name:=value" arguments (after --) go to the controller.
#   scripts/sim_stack.sh [--duration S] [--scenario NAME] [--seed N] [--mode baseline|predictor] [--predictor]
#                        [--record BAG_DIR [--record-sim-camera] [--record-compressed]] [--small]
#                        [-- extra controller ros-args]
# --record leaves out the sim's raw camera topic (camera_stream republishes the same frames on
# /camera/image_raw, which is recorded): --record-sim-camera keeps it; --record-compressed
# records /camera/image_raw as sensor_msgs/CompressedImage (JPEG) for long runs.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
. scripts/setup_env.sh
. scripts/lib.sh
DURATION=60; SCENARIO=sweep; SEED=0; MODE=baseline; RECORD=""; SIM_EXTRA=(); CAMERA=(--params-file config/camera.yaml)
RECORD_SIM_CAMERA=false; RECORDER_EXTRA=(); PREDICTOR=false
# --predictor: also run direction_predictor (the shipped model) and the controller in predictor mode
while [ $# -gt 0 ]; do
  case "$1" in
    --duration) DURATION=$2; shift 2 ;;
    --scenario) SCENARIO=$2; shift 2 ;;
    --seed) SEED=$2; shift 2 ;;
    --mode) MODE=$2; shift 2 ;;
    --predictor) PREDICTOR=true; MODE=predictor; shift ;;
    --record) RECORD=$2; shift 2 ;;
    --record-sim-camera) RECORD_SIM_CAMERA=true; shift ;;
    --record-compressed) RECORDER_EXTRA=(-p "compress:=['/camera/image_raw']"); shift ;;
    --small) CAMERA=(--params-file config/camera.yaml -p width:=320 -p height:=240); shift ;;
    --) shift; break ;;
    *) echo "unknown option $1" >&2; exit 2 ;;
  esac
done
pick_domain
register_stack "sim_stack.sh (scenario $SCENARIO)"
trap 'stop_nodes; unregister_stack' EXIT INT TERM
SIMT=(-p use_sim_time:=true)
ROBOT=(--params-file config/robot.yaml)
start_node camera_stream lapcam_nodes.camera_stream "${CAMERA[@]}" "${SIMT[@]}" -p source:=topic
start_node tool_tracker lapcam_nodes.tool_tracker_node --params-file config/tracker.yaml "${SIMT[@]}"
if $PREDICTOR; then
  start_node direction_predictor lapcam_nodes.direction_predictor --params-file config/predictor.yaml "${SIMT[@]}"
fi
start_node speech_override lapcam_nodes.speech_override --params-file config/speech.yaml
start_node lens_cleaning_supervisor lapcam_nodes.lens_cleaning_supervisor "${ROBOT[@]}" \
  --params-file config/supervisor.yaml "${SIMT[@]}"
# LAPCAM_CONTROLLER_PRIORITY=50 (demo.sh sets it): the controller under SCHED_FIFO where the system
# grants it (its log says when not); on two cores the renderer and tracker otherwise preempt its cycle.
start_node ibvs_rcm_controller lapcam_nodes.ibvs_rcm_controller "${ROBOT[@]}" "${CAMERA[@]}" \
  --params-file config/controller.yaml "${SIMT[@]}" -p mode:="$MODE" \
  -p realtime_priority:="${LAPCAM_CONTROLLER_PRIORITY:-0}" "$@"
WAIT="camera_stream,tool_tracker,ibvs_rcm_controller,lens_cleaning_supervisor"
if $PREDICTOR; then WAIT="$WAIT,direction_predictor"; fi
if [ -n "$RECORD" ]; then
  WAIT="$WAIT,bag_recorder"
  SIM_EXTRA=(-p "wait_for_subscribers:=['bag_recorder']")
  EXCLUDE="'/rosout', '/parameter_events'"
  if ! $RECORD_SIM_CAMERA; then
    EXCLUDE="$EXCLUDE, '/sim/camera/image_raw'"
    SIM_EXTRA+=(-p "wait_for_subscribers_skip:=['/sim/camera/image_raw']")
  fi
  start_node bag_recorder lapcam_nodes.bag_recorder "${SIMT[@]}" -p output:="$RECORD" -p topics:="['all']" \
    -p exclude:="[$EXCLUDE]" "${RECORDER_EXTRA[@]}"
fi
# The simulator runs in the foreground and sets the duration; the rest stop when it ends.
python -m sim.sim_node --ros-args "${ROBOT[@]}" "${CAMERA[@]}" --params-file config/sim.yaml \
  -p scenario:="$SCENARIO" -p seed:="$SEED" -p duration:="$DURATION" \
  -p wait_for_nodes:="[$(echo "$WAIT" | sed "s/[^,]*/'&'/g")]" "${SIM_EXTRA[@]}" 2>&1 | tee "$LAPCAM_LOGDIR/sim.log"
stop_nodes
echo "[lapcam] logs in $LAPCAM_LOGDIR"
