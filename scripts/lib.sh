# Shared by the node-set scripts: start nodes in the background, stop them by pid.
# shellcheck shell=bash
LAPCAM_PIDS=()
LAPCAM_LOGDIR="${LAPCAM_LOGDIR:-$(mktemp -d -t lapcam-logs-XXXXXX)}"
mkdir -p "$LAPCAM_LOGDIR"

# start_node NAME MODULE [ros args...]: run `python -m MODULE --ros-args ...` in the background.
start_node() {
  local name=$1 module=$2; shift 2
  python -m "$module" --ros-args -r __node:="$name" "$@" > "$LAPCAM_LOGDIR/$name.log" 2>&1 &
  LAPCAM_PIDS+=("$!")
  echo "[lapcam] started $name (pid $!, log $LAPCAM_LOGDIR/$name.log)"
}

stop_nodes() {
  local pid
  for pid in "${LAPCAM_PIDS[@]}"; do kill -INT "$pid" 2>/dev/null || true; done
  for pid in "${LAPCAM_PIDS[@]}"; do
    for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$pid" 2>/dev/null || true
  done
  LAPCAM_PIDS=()
}

# A private domain for simulator runs, so two runs on one machine never hear each other: the
# same lock files as the tests (tests/dds_utils.py), held by this shell until it exits.
pick_domain() {
  if [ -z "${ROS_DOMAIN_ID:-}" ]; then
    local i fd
    for i in $(shuf -i 1-100); do
      exec {fd}>"${TMPDIR:-/tmp}/lapcam-ros-domain-$i.lock"
      if flock -n "$fd"; then export ROS_DOMAIN_ID=$i; break; fi
      exec {fd}>&-
    done
    [ -n "${ROS_DOMAIN_ID:-}" ] || { echo "[lapcam] no free ROS_DOMAIN_ID in 1..100" >&2; return 1; }
  fi
  echo "[lapcam] ROS_DOMAIN_ID=$ROS_DOMAIN_ID, discovery ${ROS_AUTOMATIC_DISCOVERY_RANGE} (profile $FASTRTPS_DEFAULT_PROFILES_FILE)"
}
