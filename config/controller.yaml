# ibvs_rcm_controller (lapcam_nodes/ibvs_rcm_controller.py). Use with robot.yaml and camera.yaml.
# Every value here is the default of its dataclass (ControllerParams, IbvsRcmGains, SafetyLimits in
# lapcam_nodes/core/, LoopSettings in core/realtime.py): this file documents them and changes none.
/**:
  ros__parameters:
    rate_hz: 100.0
    realtime_priority: 0         # > 0: the cycle thread (wall time) or the node (sim time) under SCHED_FIFO
                                 # at this priority (real arm; needs root/CAP_SYS_NICE; the log and
                                 # /diagnostics 'scheduling' say when it is not granted). demo.sh, controller_only.sh: 50.
    # The cycle's timing (lapcam_nodes/core/realtime.py, LoopSettings).
    loop:
      own_thread: true           # wall time: the cycle on its own thread woken at absolute deadlines
                                 # (clock_nanosleep TIMER_ABSTIME); false: a ROS timer. On sim time
                                 # (use_sim_time) it is always a ROS timer, so it follows /clock.
      lock_memory: true          # mlockall when root or RLIMIT_MEMLOCK unlimited; else a log line says not
      gc_period_s: 1.0           # automatic GC is off after start-up (start-up objects frozen); the young
                                 # generations are collected after a cycle's outputs are sent, this often
      gc_full_period_s: 60.0     # and a full collection this often (0: never)
      switch_interval_s: 0.0005  # sys.setswitchinterval: how long the woken cycle thread can wait for the
                                 # GIL held by the executor thread (Python's default is 5 ms)
      wake_early_s: 0.001        # wake this long before each deadline and poll the clock (yielding the GIL)
                                 # to it: a vCPU woken from a whole period's halt runs the cycle ~2x slower
                                 # (benchmarks/controller.txt, with and without). Costs this much of a core
                                 # per period (10 % at 1 ms, 100 Hz); 0: sleep to the deadline itself
    mode: baseline               # baseline: keep the tool tip at the principal point (reactive IBVS);
                                 # predictor: execute DirectionCommand from the predictor / voice
    # Staleness: past these ages (s, node clock) the controller holds (brakes to rest).
    joint_state_timeout: 0.1
    image_timeout: 0.3           # camera_info of each frame
    tool_timeout: 0.3
    direction_timeout: 0.5       # TTL of a predictor command that carries ttl = 0
    voice_timeout: 2.0           # TTL of a voice command that carries ttl = 0
    min_tool_confidence: 0.3     # below it the tool counts as not visible
    z_d: 0.08                    # m, feature depth in J_int when the tracker gives none
    feature_deadband_px: 8.0     # baseline: no lateral motion while |f - principal point| is inside it
    predictor_keep_in: 0.6       # baseline: a predictor direction drives only while the tracked tool is within
                                 # this share of the half-image from the principal point (the larger of
                                 # |du|/(w/2), |dv|/(h/2)); beyond it the reactive centring brings the tool back
                                 # first (a wrong predicted pan does not push it further out); >= 1: anywhere.
                                 # Voice commands are not limited
    lost_withdraw_s: 1.0         # baseline: the tracker (fresh) has reported the tool unseen this long and the scope
                                 # is deeper than the working depth (lambda_desired; a direction command's chosen
                                 # depth is forgotten): withdraw to it, laterally still, so the view widens until
                                 # the tool is back. Withdrawal only; a stale tracker still holds. 0: hold instead
    s_u: 40.0                    # px shift of f_d per lateral direction step (Appendix B)
    s_v: 40.0
    s_z_mm: 5.0                  # mm of insertion change per depth step
    depth_ramp_s: 0.3            # s: a direction command's depth push (its dz step) ramps in and out over this
                                 # time instead of within one cycle: one predicted "closer" (alive for its 0.3 s
                                 # TTL) starts and stops the scope smoothly; a held command's speed is the same;
                                 # the depth then held is where that motion ends (0: at once)
    lambda_desired: .nan         # baseline penetration ratio; NaN = lambda_initial from robot.yaml
                                 # (after a direction command the baseline keeps the depth it left)
    rcm_fault_mm: 2.0            # RCM error that stops motion (latched until reset)
    max_direction_rate_hz: 200.0 # per channel (predictor topic, voice topic): a command closer than
                                 # 1/rate to the last accepted one is a flood: dropped, counted, logged
                                 # once a second (streams at the 100 Hz control rate pass)
    cleaning_timeout: 1.0        # s: an active CleaningState not re-announced within this holds
                                 # (the supervisor re-announces it at its update rate while active)
    k_joint: 1.0                 # 1/s, joint-space servo toward a stored pose (cleaning: restore)
    shutdown_brake_s: 1.0        # on SIGINT/SIGTERM: brake to rest at the acceleration limit (at most
                                 # this long), then send zero, then exit
    heartbeat_topic: /lapcam/controller/heartbeat   # std_msgs/UInt64, one per cycle, for the arm side
    # IBVS-RCM gains (diagonal K_f, K_rcm in 1/s), null-space gain for lambda, weighting and damping of J#.
    k_f: [1.5, 1.5]
    k_rcm: [5.0, 5.0, 5.0]       # also the filter's first-order RCM correction (one gain)
    k_lambda: 3.0                # 1/s: lambda toward lambda_d, in the null space (baseline) or as a task
                                 # row that holds the depth while direction commands drive (voice, predictor)
    lambda_weight: 10.0          # cost of sliding lambda in J#'s minimum norm. 1 is the paper's plain J#,
                                 # which also uses depth to centre the image (the camera then travels
                                 # several times further in z: python -m sim.closed_loop --set lambda_weight=1)
    k_joint_limits: 0.0          # 1/s, null-space push toward mid-range joints (0 = the paper's law)
    damping: 1.0e-4              # mu^2 (max) of the damped pseudo-inverse
    singular_threshold: 0.02     # damping starts below this smallest singular value (0: constant damping)
    roll_rate: 0.35              # rad/s about the optical axis for a command with droll = +-1 (has_roll);
                                 # droll = 0 holds the roll; without has_roll the roll is left free
    # Output in ros2_control's forward-command convention.
    command_interface: velocity  # velocity: joint velocities; position: positions integrated from them
    command_topic: ""            # "": /velocity_controller/commands (velocity) or
                                 # /joint_group_position_controller/commands (position); or any topic
    instruments_topic: /lapcam/instruments  # both tools with identities (tool_tracker), for framing
    # What the baseline centres (lapcam_nodes/core/instruments.py, FramingParams); with fewer than two
    # usable instruments every mode follows the primary tool.
    framing:
      mode: primary              # primary: the tracked tool; midpoint: both tips' midpoint; fit: the
                                 # midpoint, and the depth moved so that both stay in view
      fit_spread: 0.4            # fit: the tips' spread to aim for (larger of |du|/width, |dv|/height) ...
      fit_band: 0.08             # ... within +- this the depth holds; with one tool the fit holds its depth
      fit_gain_mm: 150.0         # mm of withdrawal (advance) per unit of spread above (below) the band
      fit_max_out_mm: 100.0      # the fit withdraws at most this far behind the baseline depth ...
      fit_max_in_mm: 0.0         # ... and advances at most this far, and only once the view is centred
      by_strategy: [""]          # the framing chosen by the strategy in force (mode baseline): entries
                                 # "strategy=mode", e.g. ["stable_hold=fit", "local_workspace_shift=midpoint"];
                                 # the strategy is the one a fresh predictor command names (a knowledge base's
                                 # "#2" suffix ignored); a predicted zero direction leaves the view to this
                                 # framing. [""]: ``mode`` whatever the strategy (none is mapped by default:
                                 # no measurement yet says which strategy gains from which framing)
    # Safety limits: all enforced by the QP filter (lapcam_nodes/core/safety_filter.py).
    limits:
      velocity_scale: 0.5        # of the URDF joint velocity limits
      q_margin: 0.05             # rad kept from each joint limit
      qddot_max: 2.0             # rad/s^2
      stop_time_s: 0.08          # s: joint speeds are capped at qddot_max x this, so any stop (a hold, the
                                 # arm side's watchdog braking at the same limit) completes within it; with the
                                 # 20 ms watchdog that bounds a controller kill to 100 ms of motion. It costs
                                 # centring accuracy (python -m sim.closed_loop --set limits.stop_time_s=0); 0 = off
      v_tip_max: 0.05            # m/s, scope tip speed
      lam_min: 0.2               # penetration ratio range
      lam_max: 0.9
      lam_dot_max: 0.2           # 1/s
      lam_ddot_max: 1.0          # 1/s^2, braking assumed near the lambda box
      rcm_tolerance: 0.005       # m; the filter refuses to move past it
      check_tolerance: 1.0e-6    # the filter's own check of each answer, scaled by (1 + |x|_inf)
      qp_solver: daqp            # daqp: dual active set, exact vertex (falls back to OSQP on a numerical
                                 # failure); osqp: ADMM + polish + KKT polish. Either answer is verified
                                 # by the filter's own check before it is sent (figures: benchmarks/controller.txt)
      # No-go region as half-spaces n . p_tip <= b, flattened [nx, ny, nz, b, ...]:
      # keep the scope tip at least 15 mm above the tissue plane (z = -0.085).
      workspace: [0.0, 0.0, -1.0, 0.07]
      workspace_decel: 0.5       # m/s^2, tip braking assumed near a half-space
