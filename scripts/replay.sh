#!/usr/bin/env bash
# Replay a bag with its recorded timing and /clock (sim time follows the bag).
#   scripts/replay.sh BAG [--rate R] [--start S] [--duration D] [--loop] [--topics a,b]
#                         [--exclude a,b] [--remap /a:=/b,...] [--no-clock] [--with-commands]
#                         [--wait-for node1,node2] [--rt-priority N] [--stack [--prefix /replay] [--record OUT]]
#                         [-- extra controller ros-args]
#  --wait-for       start once these nodes are up and matched (e.g. a viewer or a test)
#  --rt-priority N  publish from a SCHED_FIFO thread at priority N (needs root or CAP_SYS_NICE)
#  --with-commands  also republish recorded joint command topics (off by default: a replay
#                   must never drive an arm listening on this domain)
#  --stack          also run the perception + control nodes on sim time: tool_tracker and
#                   ibvs_rcm_controller (plus camera_stream when the bag has only the sim's
#                   camera topic), their outputs under PREFIX (default /replay), e.g.
#                   /replay/lapcam/controller/status, /replay/velocity_controller/commands
#  --record OUT     with --stack: record the stack's outputs (+ /clock) to bag OUT, sim time
# Without --stack: into your running stack (or your ROS_DOMAIN_ID); with --stack: a private
# domain of its own, which say.sh and record.sh then find. Localhost-only DDS.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
usage() { sed -n '2,16p' "$0" | sed 's/^# \{0,1\}//'; }
[ $# -ge 1 ] || { usage >&2; exit 2; }
case "$1" in -h|--help) usage; exit 0 ;; -*) usage >&2; exit 2 ;; esac
BAG=$(realpath -m -- "$1"); shift
RATE=1.0; START=0.0; DURATION=0.0; LOOP=false; CLOCK=true; TOPICS=""; EXCLUDE=""; REMAP=""
WITH_COMMANDS=false; STACK=false; PREFIX=/replay; RECORD=""; WAIT_FOR=""; RT=0
COMMAND_TOPICS="/velocity_controller/commands,/joint_group_position_controller/commands"
while [ $# -gt 0 ]; do
  case "$1" in
    --rate) RATE=$2; shift 2 ;;
    --start) START=$2; shift 2 ;;
    --duration) DURATION=$2; shift 2 ;;
    --loop) LOOP=true; shift ;;
    --topics) TOPICS=$2; shift 2 ;;
    --exclude) EXCLUDE=$2; shift 2 ;;
    --remap) REMAP=$2; shift 2 ;;
    --no-clock) CLOCK=false; shift ;;
    --with-commands) WITH_COMMANDS=true; shift ;;
    --wait-for) WAIT_FOR=$2; shift 2 ;;
    --rt-priority) RT=$2; shift 2 ;;
    --stack) STACK=true; shift ;;
    --prefix) PREFIX=${2%/}; shift 2 ;;
    --record) RECORD=$(realpath -m -- "$2"); shift 2 ;;
    --) shift; break ;;
    *) echo "unknown option $1" >&2; usage >&2; exit 2 ;;
  esac
done
[ -e "$BAG" ] || { echo "error: no such bag: $BAG" >&2; exit 2; }
[ -z "$RECORD" ] || $STACK || { echo "error: --record needs --stack" >&2; exit 2; }
$STACK && ! $CLOCK && { echo "error: --stack needs /clock (drop --no-clock)" >&2; exit 2; }
# "a,b" -> ROS parameter list ['a', 'b'] ("" -> [''], i.e. none)
plist() { local IFS=, out="" x; for x in $1; do [ -n "$x" ] && out+="${out:+, }'$x'"; done; echo "[${out:-''}]"; }
cd "$ROOT"
. scripts/setup_env.sh
. scripts/lib.sh
$WITH_COMMANDS || EXCLUDE="${EXCLUDE:+$EXCLUDE,}$COMMAND_TOPICS"
PLAYER=(-p bag:="$BAG" -p rate:="$RATE" -p start_offset:="$START" -p duration:="$DURATION"
        -p loop:="$LOOP" -p publish_clock:="$CLOCK" -p realtime_priority:="$RT")
if ! $STACK; then
  use_stack     # into your running stack (or your ROS_DOMAIN_ID)
  echo "[lapcam] discovery ${ROS_AUTOMATIC_DISCOVERY_RANGE}" >&2
  exec python -m lapcam_nodes.bag_player --ros-args "${PLAYER[@]}" -p topics:="$(plist "$TOPICS")" \
    -p exclude:="$(plist "$EXCLUDE")" -p remap:="$(plist "$REMAP")" -p wait_for_nodes:="$(plist "$WAIT_FOR")"
fi

# --stack: what the bag holds decides which nodes run (camera size from its CameraInfo).
read -r HAS_IMAGE HAS_SIM_IMAGE WIDTH HEIGHT < <(python - "$BAG" <<'PY'
import sys
from lapcam_nodes.bag import BagReader
r = BagReader(sys.argv[1])
t = r.topics()
w = h = 0
for topic in ("/camera/camera_info", "/sim/camera/camera_info"):
    if topic in t:
        for _, _, _, m in r.decoded(topics=[topic]):
            w, h = m.width, m.height
            break
        break
print(int("/camera/image_raw" in t), int("/sim/camera/image_raw" in t), w, h)
PY
)
[ "$HAS_IMAGE" = 1 ] || [ "$HAS_SIM_IMAGE" = 1 ] || { echo "error: $BAG has no camera images" >&2; exit 2; }
[ "$WIDTH" != 0 ] || { echo "error: $BAG has no CameraInfo (camera size unknown)" >&2; exit 2; }
pick_domain     # a stack of its own (it publishes /clock), found by say.sh and record.sh
register_stack "replay.sh --stack ($(basename "$BAG"))"
trap 'stop_nodes; unregister_stack' EXIT INT TERM
SIMT=(-p use_sim_time:=true)
CAMERA=(--params-file config/camera.yaml -p width:="$WIDTH" -p height:="$HEIGHT")
TOOL="$PREFIX/lapcam/tool_tip"; INST="$PREFIX/lapcam/instruments"; STATUS="$PREFIX/lapcam/controller/status"; CMD="$PREFIX/velocity_controller/commands"
WAIT="tool_tracker,ibvs_rcm_controller${WAIT_FOR:+,$WAIT_FOR}"
LINKS="$TOOL,$INST"   # tracker -> controller: play once the graph shows both ends (status -> recorder below)
if [ "$HAS_IMAGE" != 1 ]; then  # only the sim's raw camera: relay it as the live stack does
  start_node camera_stream lapcam_nodes.camera_stream "${CAMERA[@]}" "${SIMT[@]}" -p source:=topic
  WAIT="$WAIT,camera_stream"
fi
if [ -z "$PREFIX" ]; then  # outputs under their own names: do not also play the recorded ones
  EXCLUDE="${EXCLUDE:+$EXCLUDE,}/lapcam/tool_tip,/lapcam/instruments,/lapcam/controller/status"
fi
start_node tool_tracker lapcam_nodes.tool_tracker_node --params-file config/tracker.yaml "${SIMT[@]}" -p tool_topic:="$TOOL" \
  -p instruments_topic:="$INST"
start_node ibvs_rcm_controller lapcam_nodes.ibvs_rcm_controller --params-file config/robot.yaml \
  "${CAMERA[@]}" --params-file config/controller.yaml "${SIMT[@]}" \
  -p tool_topic:="$TOOL" -p instruments_topic:="$INST" -p status_topic:="$STATUS" -p command_topic:="$CMD" "$@"
if [ -n "$RECORD" ]; then
  start_node bag_recorder lapcam_nodes.bag_recorder "${SIMT[@]}" -p output:="$RECORD" \
    -p topics:="$(plist "$TOOL,$INST,$STATUS,$CMD,/clock")"
  WAIT="$WAIT,bag_recorder"; LINKS="$LINKS,$STATUS,$CMD"
fi
python -m lapcam_nodes.bag_player --ros-args "${PLAYER[@]}" -p topics:="$(plist "$TOPICS")" \
  -p exclude:="$(plist "$EXCLUDE")" -p remap:="$(plist "$REMAP")" \
  -p wait_for_nodes:="$(plist "$WAIT")" -p wait_for_topics:="$(plist "$LINKS")" 2>&1 | tee "$LAPCAM_LOGDIR/bag_player.log"
stop_nodes
echo "[lapcam] logs in $LAPCAM_LOGDIR" >&2
