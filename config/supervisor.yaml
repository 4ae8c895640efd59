# lens_cleaning_supervisor (lapcam_nodes/lens_cleaning_supervisor.py). Use with robot.yaml.
# View-quality thresholds are documented in lapcam_nodes/core/view_quality.py (ViewQualityParams).
/**:
  ros__parameters:
    trigger_hold_s: 1.5        # SEVERE fog or contamination must last this long to start a cleaning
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
