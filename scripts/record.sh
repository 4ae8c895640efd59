#!/usr/bin/env bash
# Record topics to a rosbag2-compatible MCAP bag (zstd chunks) until Ctrl-C / SIGTERM.
#   scripts/record.sh OUT_DIR [TOPIC ...] [--sim-time] [--exclude REGEX] [--with-sim-camera]
#                     [--compress TOPIC] [--compress-format jpeg|png] [-- extra recorder ros-args]
# No topics (or "all") records every topic that appears. /sim/camera/image_raw is left out
# (camera_stream republishes the same frames as /camera/image_raw); --with-sim-camera keeps it.
# --compress TOPIC records that Image topic as TOPIC/compressed (sensor_msgs/CompressedImage,
# as image_transport's compressed plugin; JPEG by default): for long recordings.
# Records your running stack (sim_stack.sh, replay.sh --stack) unless you set ROS_DOMAIN_ID;
# localhost-only DDS.
# After a hard kill: python -m lapcam_nodes.bag.cli recover OUT_DIR OUT_DIR.recovered
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
usage() { sed -n '2,10p' "$0" | sed 's/^# \{0,1\}//'; }
[ $# -ge 1 ] || { usage >&2; exit 2; }
case "$1" in -h|--help) usage; exit 0 ;; -*) usage >&2; exit 2 ;; esac
OUT=$(realpath -m -- "$1"); shift
TOPICS=(); EXTRA=(); EXCLUDE=("/rosout" "/parameter_events"); SIM_CAMERA=0; COMPRESS=(); FORMAT=jpeg
while [ $# -gt 0 ]; do
  case "$1" in
    --sim-time) EXTRA+=(-p use_sim_time:=true); shift ;;
    --exclude) EXCLUDE+=("$2"); shift 2 ;;
    --with-sim-camera) SIM_CAMERA=1; shift ;;
    --compress) COMPRESS+=("$2"); shift 2 ;;
    --compress-format) FORMAT=$2; shift 2 ;;
    --) shift; EXTRA+=("$@"); break ;;
    -*) echo "unknown option $1" >&2; usage >&2; exit 2 ;;
    *) TOPICS+=("$1"); shift ;;
  esac
done
[ ${#TOPICS[@]} -gt 0 ] || TOPICS=(all)
case " ${TOPICS[*]} " in *" /sim/camera/image_raw "*) SIM_CAMERA=1 ;; esac  # named: recorded
[ "$SIM_CAMERA" = 1 ] || EXCLUDE+=("/sim/camera/image_raw")
# bash list -> ROS parameter list: ['a', 'b']
plist() { local out="" x; for x in "$@"; do out+="${out:+, }'$x'"; done; echo "[$out]"; }
[ ${#COMPRESS[@]} -eq 0 ] || EXTRA+=(-p compress:="$(plist "${COMPRESS[@]}")" -p compress_format:="$FORMAT")
cd "$ROOT"
. scripts/setup_env.sh
. scripts/lib.sh
use_stack
echo "[lapcam] recording $(plist "${TOPICS[@]}") to $OUT, excluding $(plist "${EXCLUDE[@]}")" >&2
exec python -m lapcam_nodes.bag_recorder --ros-args -p output:="$OUT" \
  -p topics:="$(plist "${TOPICS[@]}")" -p exclude:="$(plist "${EXCLUDE[@]}")" ${EXTRA[@]+"${EXTRA[@]}"}
