# tool_tracker (lapcam_nodes/tool_tracker_node.py): the instrument-tip tracker's thresholds,
# each the TrackerParams default (lapcam_nodes/core/tool_tracker.py; tests/test_params.py keeps
# them equal). Pixel sizes are at the working resolution (work_long_side).
/**:
  ros__parameters:
    tracker:
      work_long_side: 320           # px; images are downscaled to this long side first
      # pixel classification
      redness_offset: 20.0          # grey levels added to max(R,G,B) in rn's denominator
      field_dark_v: 12              # max(R,G,B) <= this may be the black field stop ...
      stop_depth_fraction: 0.12     # ... if it hugs the picture's edge (within this x short side)
      bar_dark_share: 0.97          # edge rows/columns this dark are bars around the picture
      specular_min: 235             # min(R,G,B) >= this is a specular highlight (not classified)
      rel_threshold: 0.35           # instrument: rn < rel_threshold * median tissue rn ...
      thr_min: 0.0                  # ... clipped to [thr_min, thr_max]
      thr_max: 0.12
      # morphology / components
      open_px: 3                    # opening kernel (removes speckle)
      close_px: 5                   # closing kernel (bridges highlights on metal)
      border_margin_px: 5           # "touches the border": within this of image edge / field stop
      rim_px: 12                    # rim of the field where thin structures are removed ...
      rim_open_px: 9                # ... by an opening with this kernel (0: off)
      min_tip_border_px: 8.0        # a tip closer than this to the border is not a tip
      min_border_pixels: 4          # component pixels inside the border band needed
      max_border_fraction: 0.35     # at most this fraction of the component in the band
      min_area_fraction: 0.003      # of the field area
      full_area_fraction: 0.03      # area at which the area term of confidence saturates
      min_elongation: 1.5           # sqrt(lambda1 / lambda2) of the pixel covariance
      full_elongation: 5.0
      min_solidity: 0.45            # area / convex-hull area (a shaft is nearly convex)
      full_solidity: 0.85
      # contrast / confidence
      ring_px: 7                    # width of the tissue ring around a component
      min_contrast: 0.08            # median ring rn - mean component rn
      full_contrast: 0.22
      min_confidence: 0.3           # visible only at or above this
      tip_band_px: 2.0              # tip = mean of boundary points within this of the far end,
      tip_band_width_fraction: 0.33  # or within this fraction of the shaft width if larger
      tip_regrow_px: 2              # regrow thin tips lost in the opening by this much
      level_offsets: [0.0, -0.06, -0.12]  # rn thresholds: thr + offset, loose first
      split_px: [7, 11]             # openings tried on a large component that fails
      split_min_area_factor: 3.0    # ... when it is at least this many times min area
      refine_below: 0.45            # passing components below this confidence are refined too
      duplicate_px: 12.0            # candidates with tips or entries this close are one
      max_candidates: 4
      # temporal (ToolTipTracker only)
      smoothing_tau_s: 0.04         # exponential smoothing time constant of the tip position
      reset_jump_px: 40.0           # jumps larger than this (input px) restart the smoothing
      gate_px: 60.0                 # candidates farther than this from the track are new tools
      acquire_count: 2              # consecutive detections before a new track is reported
      hold_s: 0.15                  # keep reporting the last tip through dropouts this long
      hold_confidence_decay: 0.5    # confidence multiplier reached at the end of a hold
    # Both instruments with identities (lapcam_nodes/core/instruments.py, InstrumentParams), published
    # on instruments_topic (/lapcam/instruments) from the tracker's candidates of each frame.
    instruments:
      gate_px: 80.0                 # a candidate costing more than this from a track is not it
      entry_weight: 1.0             # cost = |tip - predicted tip| + entry_weight x |entry - track entry|
      acquire_count: 2              # consecutive matched frames before a track is reported
      lost_s: 0.5                   # an unseen track keeps its identity this long (occlusions, crossings)
      velocity_tau_s: 0.2           # s, smoothing of the tip velocity used for the prediction
      max_predict_s: 0.2            # the prediction extrapolates at most this far
      min_confidence: 0.3           # candidates below this are ignored
