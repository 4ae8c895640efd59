"""ibvs_rcm_controller: 100 Hz IBVS-RCM control behind the QP safety filter.

Thin shell around lapcam_nodes.core.controller.ControllerCore: it turns messages
into `set_*` calls (stamped with the node clock, so staleness works in sim and wall
time alike), runs `step` on a timer and publishes the joint command in
ros2_control's forward-command convention plus a ControllerStatus every cycle.

Timing: on wall time the cycle runs on its own thread woken at absolute deadlines
(core/realtime.py: clock_nanosleep TIMER_ABSTIME, SCHED_FIFO at realtime_priority and
mlockall when granted, the garbage collector frozen/disabled and run after a cycle's
outputs are sent); subscription callbacks stay on the executor thread and share the core
with the cycle under one lock. On sim time (use_sim_time) the cycle is a ROS timer, so it
follows /clock (the sim runs in lockstep). /diagnostics reports the period, the compute
(wall and CPU time of the thread) and the missed deadlines measured inside the node.

Fail-safe duties of the shell: a cycle that raises brakes and reports (the loop goes
on); on SIGINT/SIGTERM/shutdown it brakes to rest and sends zero before it exits; a
heartbeat (std_msgs/UInt64, one per cycle) lets the arm side watch it; the channel of
a direction is the topic it came on, never its `source` field; health on /diagnostics,
whose key/values (voice_stop, cleaning_state, estop) let a restarted speech_override
or supervisor recover the latches the controller holds. A kill -9 runs none of this:
that is the arm side's command watchdog (README, "Running on a real arm").

    python -m lapcam_nodes.ibvs_rcm_controller --ros-args \
        --params-file config/robot.yaml --params-file config/camera.yaml \
        --params-file config/controller.yaml
"""
from __future__ import annotations

import math
import threading
import time
import traceback
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, JointState
from std_msgs.msg import Bool, Float64MultiArray, UInt64
from std_srvs.srv import Trigger

from lapcam_msgs.msg import CleaningState, ControllerStatus, DirectionCommand, InstrumentArray, ToolObservation
from lapcam_nodes import topics
from lapcam_nodes.common import (ERROR, LATCHED_QOS, OK, RELIABLE_QOS, ROBOT_PARAMS, SENSOR_QOS, WARN, Health,
                                 RateMeter, declare, declare_params, now_sec, run, set_realtime_priority,
                                 stamp_to_sec)
from lapcam_nodes.core.camera import CameraModel
from lapcam_nodes.core.controller import (MODE_TRACKING, PREDICTOR, VOICE, controller_from_params,
                                          controller_param_defaults)
from lapcam_nodes.core.realtime import DeadlineLoop, GcGuard, LoopSettings, lock_memory, set_thread_fifo


#: The node's own parameters (the core's come from its dataclasses: controller_param_defaults()).
NODE_PARAMS = dict(
    realtime_priority=0, command_topic="", shutdown_brake_s=1.0,
    joint_states_topic=topics.JOINT_STATES, camera_info_topic=topics.CAMERA_INFO,
    tool_topic=topics.TOOL_TIP, instruments_topic=topics.INSTRUMENTS, direction_topic=topics.DIRECTION,
    voice_topic=topics.VOICE_OVERRIDE, voice_hold_topic=topics.VOICE_HOLD, estop_topic=topics.ESTOP,
    cleaning_topic=topics.CLEANING_STATE, status_topic=topics.CONTROLLER_STATUS,
    heartbeat_topic=topics.CONTROLLER_HEARTBEAT)


def _locked(fn):
    """Run a callback under the node's lock: the cycle may run on its own thread."""
    def wrapper(self, *a, **kw):
        with self._lock:
            return fn(self, *a, **kw)
    wrapper.__name__, wrapper.__doc__ = fn.__name__, fn.__doc__
    return wrapper


class IbvsRcmControllerNode(Node):
    def __init__(self):
        super().__init__("ibvs_rcm_controller")
        self._lock = threading.Lock()
        # Every core parameter is declared from its dataclass (one default each: config/controller.yaml
        # lists them); the camera from CameraModel (config/camera.yaml), the loop from LoopSettings.
        core_names = controller_param_defaults()
        p = declare(self, **ROBOT_PARAMS, **core_names, **NODE_PARAMS)
        self.params = p
        cam = declare_params(self, CameraModel)
        self.loop_settings = declare_params(self, LoopSettings, "loop.")
        self.core = controller_from_params({k: p[k] for k in core_names}, p, cam)
        cp = self.core.p
        self.joint_names = list(p["joint_names"])
        self.position_mode = cp.command_interface == "position"
        # ros2_control's forward-command topics: velocities or positions (topics.py), unless named
        self.command_topic = p["command_topic"] or (topics.POSITION_COMMAND if self.position_mode
                                                    else topics.VELOCITY_COMMAND)
        self._last_logged: dict[str, float] = {}
        self.dt = 1.0 / cp.rate_hz

        self.cycle_errors = 0
        self.last_error = ""
        self.heartbeat = 0
        self.out = None
        self.cycles = RateMeter(60.0)      # compute time per cycle (figures over the last minute)
        self.cycles_cpu = RateMeter(60.0)  # the same cycles, CPU time of the thread
        self.periods = RateMeter(60.0)     # wall time between cycles
        self.missed = 0                    # cycles later than 1.5 periods
        self._t_prev_cycle: float | None = None
        self._closing = False
        self.cmd_pub = self.create_publisher(Float64MultiArray, self.command_topic, RELIABLE_QOS)
        self.status_pub = self.create_publisher(ControllerStatus, p["status_topic"], RELIABLE_QOS)
        self.heartbeat_pub = self.create_publisher(UInt64, p["heartbeat_topic"], RELIABLE_QOS)
        self.create_subscription(JointState, p["joint_states_topic"], self.on_joint_state, SENSOR_QOS)
        self.create_subscription(CameraInfo, p["camera_info_topic"], self.on_camera_info, SENSOR_QOS)
        self.create_subscription(ToolObservation, p["tool_topic"], self.on_tool, SENSOR_QOS)
        self.create_subscription(InstrumentArray, p["instruments_topic"], self.on_instruments, SENSOR_QOS)
        # The channel (and so the priority) is the topic; the message's own `source` is not trusted.
        self.create_subscription(DirectionCommand, p["direction_topic"],
                                 lambda m: self.on_direction(m, PREDICTOR), RELIABLE_QOS)
        self.create_subscription(DirectionCommand, p["voice_topic"], lambda m: self.on_direction(m, VOICE),
                                 RELIABLE_QOS)
        self.create_subscription(Bool, p["voice_hold_topic"], self.on_voice_hold, LATCHED_QOS)
        self.create_subscription(Bool, p["estop_topic"], self.on_estop, LATCHED_QOS)
        self.create_subscription(CleaningState, p["cleaning_topic"], self.on_cleaning, LATCHED_QOS)
        self.create_service(Trigger, topics.ESTOP_RESET, self.on_reset)
        self.health = Health(self, self.report)
        ls = self.loop_settings
        sim_time = bool(self.get_parameter("use_sim_time").value)
        log = self.get_logger()
        if ls.lock_memory:
            self.memory_note = lock_memory()
            (log.info if self.memory_note.startswith("memory locked") else log.warning)(self.memory_note)
        else:
            self.memory_note = "memory not locked (loop.lock_memory false)"
        self.gc = GcGuard(self.dt, ls.gc_period_s, ls.gc_full_period_s)
        self.loop: DeadlineLoop | None = None
        prio = int(p["realtime_priority"])
        self.executor_note = ""
        if ls.own_thread and not sim_time:
            self.sched_note = "pending"

            def on_start():
                self.sched_note = set_thread_fifo(prio)
                (log.warning if "NOT" in self.sched_note else log.info)(self.sched_note)

            self.loop = DeadlineLoop(self.dt, self.on_timer, on_start, name="controller_cycle",
                                     wake_early_s=ls.wake_early_s)
            self.loop_note = f"own thread, {self.loop.sleep_how}"
            if prio > 1:
                # The executor thread too, one below the cycle: the cycle waits for the GIL whenever
                # the executor holds it, and a normal-priority holder on a busy machine can sit
                # descheduled for a whole period (priority inversion through the GIL).
                self.executor_note = "executor thread: " + set_realtime_priority(prio - 1)
                log.info(self.executor_note)
        else:
            self.create_timer(self.dt, self.on_timer)
            self.sched_note = set_realtime_priority(prio)
            self.loop_note = "ROS timer (" + ("sim time: follows /clock" if sim_time else "loop.own_thread false") + ")"
            log.info(self.sched_note)
        log.info(f"mode={cp.mode}, {cp.rate_hz:.0f} Hz, cycle: {self.loop_note}, qp_solver "
                 f"{cp.limits.qp_solver}, command {cp.command_interface} on {self.command_topic}")
        self._log_rejections()   # the camera in force (configured until a valid camera_info)
        try:
            self.core.warm_up(p["initial_joint_positions"])
        except Exception as e:  # a warm-up is an optimisation: never a reason not to start
            log.warning(f"warm-up pass failed ({type(e).__name__}: {e}); the first cycle will be slow")
        self.gc.start()   # after set-up: everything built so far is frozen, automatic collection off
        if self.loop is not None:
            self.loop.start(ls.switch_interval_s)

    # ----- inputs (executor thread; the core is shared with the cycle under self._lock) ----
    def _log_rejections(self):
        """Log each kind of rejection at most once a second (a flood must not hide others), and
        the core's notes (which camera model is in force)."""
        for note in self.core.notes:
            self.get_logger().info(note)
        self.core.notes.clear()
        now = time.monotonic()
        for why in self.core.rejections:
            kind = why.split(":", 1)[0]
            if now - self._last_logged.get(kind, -math.inf) >= 1.0:
                self._last_logged[kind] = now
                self.get_logger().warning(why)
        self.core.rejections.clear()

    @_locked
    def on_joint_state(self, msg: JointState):
        try:
            index = [list(msg.name).index(n) for n in self.joint_names]
            q = [msg.position[i] for i in index]
        except (ValueError, IndexError):
            self.core.rejections.append(f"joint_states rejected: names {list(msg.name)} lack {self.joint_names}")
            return self._log_rejections()
        qdot = [msg.velocity[i] for i in index] if len(msg.velocity) == len(msg.name) else None
        self.core.set_joint_state(now_sec(self), self.joint_names, q, qdot)
        self._log_rejections()

    @_locked
    def on_camera_info(self, msg: CameraInfo):
        self.core.set_camera_info(now_sec(self), msg.k, msg.width, msg.height, stamp_to_sec(msg.header.stamp))
        self._log_rejections()

    @_locked
    def on_tool(self, msg: ToolObservation):
        # the tracker stamps its observation with the image's stamp: freshness is the image's age
        self.core.set_tool(now_sec(self), msg.visible, msg.u, msg.v, msg.confidence, msg.depth,
                           stamp_to_sec(msg.header.stamp))
        self._log_rejections()

    @_locked
    def on_instruments(self, msg: InstrumentArray):
        self.core.set_instruments(now_sec(self), [(i.visible, i.u, i.v, i.confidence) for i in msg.instruments],
                                  stamp_to_sec(msg.header.stamp))
        self._log_rejections()

    @_locked
    def on_voice_hold(self, msg: Bool):
        self.core.set_voice_stop(msg.data)
        self.get_logger().info("voice stop: holding" if msg.data else "voice resume")

    @_locked
    def on_direction(self, msg: DirectionCommand, channel: str):
        self.core.set_direction(now_sec(self), msg.du, msg.dv, msg.dz, channel, float(msg.ttl), msg.strategy_name,
                                droll=int(msg.droll) if msg.has_roll else None)
        self._log_rejections()

    @_locked
    def on_estop(self, msg: Bool):
        self.core.set_estop(msg.data)
        if msg.data:
            self.get_logger().error("E-STOP received: holding until reset")
        else:
            self.get_logger().info("e-stop input released: a reset may now clear the latch")

    @_locked
    def on_cleaning(self, msg: CleaningState):
        self.core.set_cleaning_state(msg.state, msg.lambda_target, msg.joint_target, msg.reason, now_sec(self))
        self._log_rejections()

    @_locked
    def on_reset(self, _req, resp):
        resp.success, resp.message = self.core.reset()
        self.get_logger().warning(resp.message)
        return resp

    # ----- cycle -----------------------------------------------------------------
    def on_timer(self):
        """One cycle: step, send, status; then the collector's turn (off the critical path)."""
        with self._lock:
            if self._closing:
                return
            t0 = time.perf_counter()
            c0 = time.thread_time()
            if self._t_prev_cycle is not None:
                period = t0 - self._t_prev_cycle
                self.periods.tick(1e3 * period)
                self.missed += period > 1.5 * self.dt
            self._t_prev_cycle = t0
            try:
                out = self.core.step(now_sec(self))
            except Exception as e:  # hold and report; the loop must not stop silently
                self.cycle_errors += 1
                self.last_error = f"{type(e).__name__}: {e}"
                if self.cycle_errors <= 3 or self.cycle_errors % 100 == 0:
                    self.get_logger().error(f"cycle error #{self.cycle_errors}, braking: "
                                            f"{traceback.format_exc(limit=3)}")
                out = self.core.brake_on_error(f"cycle error: {self.last_error}")
            compute_cpu_ms = 1e3 * (time.thread_time() - c0)
            compute_ms = 1e3 * (time.perf_counter() - t0)
            self.cycles.tick(compute_ms)
            self.cycles_cpu.tick(compute_cpu_ms)
            self.out = out
            self._send(out)
            self._publish_status(out, compute_ms)
        self.gc.after_cycle()

    def _send(self, out) -> None:
        """Velocities, or (position interface) the positions the core integrated from them;
        nothing in position mode before the first joint state."""
        data = out.q_cmd if self.position_mode else out.qdot
        if data is None:
            return
        self.cmd_pub.publish(Float64MultiArray(data=data.tolist()))
        self.heartbeat += 1
        self.heartbeat_pub.publish(UInt64(data=self.heartbeat))

    def close(self):
        """Stop the cycle (thread joined: nothing else sends), brake to rest within the
        acceleration limit at the control rate, then send zero."""
        with self._lock:
            self._closing = True   # a timer cycle (sim time) that still fires does nothing
        if self.loop is not None and not self.loop.stop(timeout=1.0):
            print("ibvs_rcm_controller: the cycle thread did not stop within 1 s; braking anyway")
        self.gc.stop()
        deadline = time.monotonic() + float(self.params["shutdown_brake_s"])
        try:
            while time.monotonic() < deadline:
                out = self.core.brake_on_error("shutting down")
                self._send(out)
                if not out.qdot.any():
                    break
                time.sleep(self.dt)
            if not self.position_mode:
                self.cmd_pub.publish(Float64MultiArray(data=[0.0] * len(self.joint_names)))
            self.cmd_pub.wait_for_all_acked(Duration(seconds=0.5))   # delivered before the process ends
        except Exception as e:  # the context may already be gone (external shutdown)
            print(f"ibvs_rcm_controller: could not send the final stop: {e}")

    @_locked
    def report(self):
        c, out = self.core, self.out
        latches = c.latches()
        if c.estop or c.fault or self.cycle_errors and out is not None and out.reason.startswith("cycle error"):
            level = ERROR
        elif out is None or out.mode != MODE_TRACKING:
            level = WARN
        else:
            level = OK
        msg = "starting" if out is None else (out.reason or f"tracking ({out.source})")
        if self.loop is not None and self.loop.error is not None:
            level, msg = ERROR, f"cycle thread ended: {self.loop.error!r}"
        values = dict(latches, rate_hz=f"{self.cycles.rate():.1f}", compute_ms_p50=f"{self.cycles.latency_ms(50):.3f}",
                      compute_ms_p99=f"{self.cycles.latency_ms(99):.3f}",
                      compute_cpu_ms_p50=f"{self.cycles_cpu.latency_ms(50):.3f}",
                      compute_cpu_ms_p99=f"{self.cycles_cpu.latency_ms(99):.3f}",
                      loop=self.loop_note, scheduling="; ".join(x for x in (self.sched_note, self.executor_note) if x), memory=self.memory_note,
                      gc_ms_last=f"{self.gc.last_ms:.3f}", gc_ms_max=f"{self.gc.max_ms:.3f}",
                      qp_solver=c.filter.solver_name,
                      period_ms_p50=f"{self.periods.latency_ms(50):.2f}",
                      period_ms_p99=f"{self.periods.latency_ms(99):.2f}", missed_deadlines=self.missed,
                      cycle_errors=self.cycle_errors,
                      last_error=self.last_error, clock_jumps=c.clock_jumps,
                      dropped_predictor=c.dropped[PREDICTOR], dropped_voice=c.dropped[VOICE],
                      braking=out.braking if out is not None else "", framing=out.framing if out is not None else "",
                      heartbeat=self.heartbeat)
        return level, msg, values

    def _publish_status(self, out, compute_ms: float):
        s = ControllerStatus()
        s.header.stamp = self.get_clock().now().to_msg()
        reason = out.reason
        if out.braking in ("QP", "scaled"):
            reason = f"{reason} [braking: {'braking QP on the RCM' if out.braking == 'QP' else 'scaled last command'}]"
        s.mode, s.reason, s.active_source = out.mode, reason, out.source
        s.feature = [float(x) for x in out.feature]
        s.feature_desired = [float(x) for x in out.feature_desired]
        s.lambda_ratio, s.lambda_desired = float(out.lam), float(out.lam_d)
        s.rcm_error_mm, s.tip_speed = float(out.rcm_error_mm), float(out.tip_speed)
        s.compute_ms, s.qp_ok, s.qp_max_violation = compute_ms, out.qp_ok, float(out.qp_max_violation)
        s.joint_velocity_cmd = out.qdot.tolist()
        self.status_pub.publish(s)
        if out.reason and out.mode != MODE_TRACKING:
            self.get_logger().info(f"holding: {out.reason}", throttle_duration_sec=2.0)


def main(args=None):
    return run(IbvsRcmControllerNode, args)


if __name__ == "__main__":
    main()
