# Simulator node (sim/sim_node.py). Robot and camera come from robot.yaml and camera.yaml.
/**:
  ros__parameters:
    scenario: sweep            # sweep | dwell | jumps | dissect | spread (two instruments) (sim/scenario.py)
    seed: 0
    view_angle_deg: 0.0        # 0 or 30 degree optics (use the matching URDF)
    duration: 0.0              # s of simulated time; 0 = run until stopped
    physics_rate: 100.0        # Hz, one step per controller cycle
    camera_rate: 30.0          # Hz
    use_wall_time: false       # false: publish /clock and step in lockstep with the controller
    lockstep: true             # wait for a joint command after each step (sim time only)
    lockstep_timeout: 0.5      # s of wall time to wait for it, then step with the last command
    command_timeout: 0.02      # s (sim time): command watchdog (two missed cycles); an older command
                               # brakes the arm to rest
    watchdog_decel: 2.0        # rad/s^2 of that braking (the controller's limits.qddot_max)
    publish_truth: true        # /sim/truth, for metrics only
    startup_timeout: 30.0      # s to wait for wait_for_nodes before starting the clock
    progress_period: 10.0      # s of wall time between progress lines (sim time, real-time factor,
                               # tip in view so far, ETA); 0 = none
