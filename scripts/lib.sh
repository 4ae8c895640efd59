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

# A running stack is registered (domain id, pid) in a directory only this user can read, so the
# command scripts (say, record, replay, controller_only) reach it without the user copying a
# domain id; two stacks still get two private domains and never hear each other.
LAPCAM_RUN_DIR="${LAPCAM_RUN_DIR:-${XDG_RUNTIME_DIR:-${TMPDIR:-/tmp}}/lapcam-$(id -u)}"

register_stack() {   # register_stack WHAT: call after pick_domain, in the stack's own shell
  mkdir -p "$LAPCAM_RUN_DIR" && chmod 700 "$LAPCAM_RUN_DIR"
  LAPCAM_STACK_FILE="$LAPCAM_RUN_DIR/stack-$ROS_DOMAIN_ID"
  printf 'ROS_DOMAIN_ID=%s\nLAPCAM_STACK_PID=%s\nLAPCAM_STACK_WHAT=%s\n' "$ROS_DOMAIN_ID" "$$" "$1" \
    > "$LAPCAM_STACK_FILE"
}

unregister_stack() { [ -z "${LAPCAM_STACK_FILE:-}" ] || rm -f "$LAPCAM_STACK_FILE"; }

# use_stack: the caller's ROS_DOMAIN_ID if set, else that of this user's newest running stack.
use_stack() {
  if [ -n "${ROS_DOMAIN_ID:-}" ]; then
    echo "[lapcam] ROS_DOMAIN_ID=$ROS_DOMAIN_ID (set by you)" >&2; return 0
  fi
  local f pid newest="" running=0
  for f in "$LAPCAM_RUN_DIR"/stack-*; do
    [ -f "$f" ] || continue
    pid=$(sed -n 's/^LAPCAM_STACK_PID=//p' "$f")
    if [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null; then
      running=$((running + 1))
      if [ -z "$newest" ] || [ "$f" -nt "$newest" ]; then newest=$f; fi
    else
      rm -f "$f"      # its stack is gone
    fi
  done
  if [ -z "$newest" ]; then
    echo "[lapcam] no lapcam stack of yours is running: ROS_DOMAIN_ID=0 (the ROS default)" >&2; return 0
  fi
  ROS_DOMAIN_ID=$(sed -n 's/^ROS_DOMAIN_ID=//p' "$newest"); export ROS_DOMAIN_ID
  local what; what=$(sed -n 's/^LAPCAM_STACK_WHAT=//p' "$newest")
  echo "[lapcam] talking to $what on ROS_DOMAIN_ID=$ROS_DOMAIN_ID (pid $(sed -n 's/^LAPCAM_STACK_PID=//p' "$newest"))$(
    [ "$running" -gt 1 ] && echo "; $running stacks running, the newest chosen: export ROS_DOMAIN_ID to pick another")" >&2
}
