# lens_cleaning_supervisor (lapcam_nodes/lens_cleaning_supervisor.py). Use with robot.yaml.
# View-quality thresholds are documented in lapcam_nodes/core/view_quality.py (ViewQualityParams).
/**:
  ros__parameters:
    trigger_hold_s: 1.5        # SEVERE fog must last this long to start a cleaning
    contamination_hold_s: 1.0  # CONTAMINATED must last this long: the level already needs the monitor's 0.8 s
                               # (still view) / 1.2 s (moving) persistence window, so landing -> start is
                               # 1.8-2.2 s (benchmarks/cleaning.txt; target 2.5 s)
    retract_lambda: 0.75       # penetration ratio to withdraw to: 76 mm back along the shaft from the
                               # home pose; joint 6 of the ER7 Pro stops a longer withdrawal there
    retract_tolerance: 0.01
    wait_timeout_s: 10.0       # cleaning assumed done after this long without a confirmation
    restore_pos_tol_m: 0.002   # stored pose restored within 2 mm ...
    restore_ang_tol_deg: 1.0   # ... and 1 degree
    verify_s: 2.0              # F and C must stay recovered (CLEAR/MILD) this long
    verify_timeout_s: 6.0
    max_attempts: 2            # sequences before FAILED (holds; acknowledge via /lapcam/cleaning/acknowledge)
    update_rate: 20.0          # Hz of the state machine
    # ---- Lens contamination: graded response (lapcam_nodes/core/view_quality.py, ViewQualityParams).
    # S_cont = share of the field of view persistently degraded (a coverage estimate: docs/view_quality/).
    # A test (tests/test_view_quality.py) keeps these equal to the ViewQualityParams defaults, which the node
    # and the offline event parser run with; read with view_quality.params_from_flat(ros_params(...)).
    # Chosen from `python scripts/eval_cleaning.py --small` (benchmarks/cleaning.txt) and the real clip:
    view_quality:
      tau_report: 0.05         # S_cont >= this: the coverage is reported (ViewQuality.reason, the idle
                               # CleaningState reason); the surgeon may ask for a cleaning by voice.
                               # A 10 % splatter reads above it in both views; clean views touch it now and
                               # then (smooth tissue, real clip), which only shows a number.
      tau_cont: 0.12           # S_cont >= this (CONTAMINATED) held for trigger_hold_s starts the cleaning.
                               # Above the clean maxima (real clip and clean simulated views, section 4 of
                               # the benchmark), below what a 20 % splatter reads (section 1).
      tau_cont_exit: 0.09      # leave CONTAMINATED below this for T_min (hysteresis)
      persist_window_s: 0.8    # K_w: a cell must stay degraded over this window (paper)
      motion_window_s: 1.2     # moving view: K_w of motion; smooth tissue drifting slowly through the view
                               # stays smooth over 0.8 s (clean procedures read 0.13-0.18), not over 1.2 s
      smooth_min_rel: 0.6      # smooth grey cells darker than 0.6 x the field's median are a shaft or shadow
                               # (a black shaft veiled by smoke reads grey 55-75), not a smudge
      tau_persist: 0.9         # ... in this share of its frames (paper)
      change_bg_min_s: 1.5     # still view: a cell needs this much still history before a change counts
      change_bg_max: 0.2       # ... and must have been degraded in at most this share of it ("was clear")
      change_still_min: 0.8    # the change channel needs this share of still frames in K_w
      motion_horizon_s: 3.0    # moving view: K_w of moving frames must lie within this (still frames skipped)
      lens_check: true         # moving view: a region counts only when its edges stay put in the image while
                               # the scene moves behind it; a large smooth organ drifting with the scene read
                               # as contamination without it (33 false withdrawals in 31.8 min of clean
                               # simulated procedures, benchmarks/cleaning.txt section 4)
      lens_min_travel_cells: 1.0  # ... once the scene moved 1 cell (4 px at 256) within the window
      lens_edge_ratio: 0.8     # ... kept when its edge blur in image coordinates < 0.8 x in scene coordinates
      lens_min_scene_blur: 0.08   # ... and >= 0.08 in scene coordinates (organs 0.03-0.06, splatters 0.10-0.38)
      grow_cells: 1            # soft, see-through rims: grow the cores 1 cell (4 px at 256) into weak cells
      min_region_frac: 0.01    # contaminated regions under 1 % of the view are dropped
      close_cells: 2           # close 2-cell gaps (a sharp edge behind a see-through splatter shows through)
      change_colour_levels: 25.0  # still view: weak cells next to a core whose colour left their history
      yellow_min_saturation: 90   # fat on the lens is pale yellow (HSV S ~ 120 on the simulator)
      yellow_tex_ratio: 0.45      # yellow cells are degraded below 0.45 x the frame's texture reference (fat lets
                                  # 5-20 % of the scene through; at 0.25 only half of a fat splatter was seen)
      change_keep_landing: true   # a splatter that lands on a clear still view stays a candidate when the view
                                  # then moves (the controller chasing a tool it lost behind the splatter)
