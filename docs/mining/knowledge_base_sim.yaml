format: lapcam-strategy-kb/1
n_clusters: 12
strategies:
- id: 0
  cluster: C1
  size: 7
  name: depth_approach
  base_name: depth_approach
  dominant_type: depth
  type_share:
    depth: 1.0
  direction:
  - 0
  - 0
  - 1
  direction_share:
    0,0,1: 0.429
    -1,1,1: 0.286
    1,0,1: 0.286
  action_median:
    delta_u_px: -3.84
    delta_v_px: -12.11
    delta_z: -0.04042
    lateral_px: 40.11
  duration_median_s: 2.53
  prototype:
    speed_mean: -0.0061
    speed_peak: 0.0083
    speed_var: -0.0044
    acc_mean: -0.0775
    acc_peak: -0.0533
    tip_visible_frac: -0.0107
    depth_dir: -0.2451
    depth_abs_dlogz: 0.2009
    depth_rate_mean: -0.1895
    duration: 0.1001
    delta_u: -0.0105
    delta_v: -0.1747
    delta_z: -0.416
- id: 1
  cluster: C2
  size: 8
  name: horizontal_tracking
  base_name: horizontal_tracking
  dominant_type: depth
  type_share:
    depth: 0.625
    interaction: 0.375
  direction:
  - 1
  - 0
  - 0
  direction_share:
    1,0,0: 0.625
    0,0,-1: 0.25
    0,0,0: 0.125
  action_median:
    delta_u_px: -43.6
    delta_v_px: -2.28
    delta_z: -0.00832
    lateral_px: 43.62
  duration_median_s: 1.4
  prototype:
    speed_mean: 0.3595
    speed_peak: 0.1555
    speed_var: 0.0399
    acc_mean: -0.0045
    acc_peak: 0.0312
    tip_visible_frac: 0.0
    sdef_mean: -0.03
    sdef_peak: 0.0057
    sdef_var: 0.0192
    sdef_energy: 0.0299
    depth_dir: -0.3267
    depth_abs_dlogz: -0.0649
    depth_rate_mean: -0.1751
    duration: -0.0715
    delta_u: -0.4852
    delta_v: -0.0157
    delta_z: -0.0945
- id: 2
  cluster: C3
  size: 30
  name: stable_hold
  base_name: stable_hold
  dominant_type: interaction
  type_share:
    interaction: 1.0
  direction:
  - 0
  - 0
  - 0
  direction_share:
    0,0,0: 0.967
    0,1,0: 0.033
  action_median:
    delta_u_px: 0.07
    delta_v_px: -0.05
    delta_z: 0.00024
    lateral_px: 0.51
  duration_median_s: 1.53
  prototype:
    speed_mean: 0.2021
    speed_peak: 0.1429
    speed_var: 0.0429
    acc_mean: 0.0984
    acc_peak: 0.0586
    tip_visible_frac: 0.0067
    sdef_mean: 0.3558
    sdef_peak: 0.3715
    sdef_var: 0.1964
    sdef_energy: 0.2317
    duration: -0.0068
    delta_u: -0.0059
    delta_v: -0.0236
    delta_z: -0.0019
- id: 3
  cluster: C4
  size: 16
  name: stable_hold#2
  base_name: stable_hold
  dominant_type: interaction
  type_share:
    interaction: 1.0
  direction:
  - 0
  - 0
  - 0
  direction_share:
    0,0,0: 1.0
  action_median:
    delta_u_px: 0.05
    delta_v_px: 0.11
    delta_z: 0.00023
    lateral_px: 0.32
  duration_median_s: 1.3
  prototype:
    speed_mean: -0.4439
    speed_peak: -0.3485
    speed_var: -0.0618
    acc_mean: -0.1729
    acc_peak: -0.2371
    tip_visible_frac: 0.0234
    sdef_mean: -0.2708
    sdef_peak: -0.1995
    sdef_var: -0.0862
    sdef_energy: -0.4894
    duration: -0.2083
    delta_u: -0.0146
    delta_v: -0.0954
    delta_z: 0.0035
- id: 4
  cluster: C5
  size: 12
  name: horizontal_tracking#2
  base_name: horizontal_tracking
  dominant_type: interaction
  type_share:
    interaction: 0.75
    depth: 0.25
  direction:
  - -1
  - 0
  - 0
  direction_share:
    0,0,0: 0.333
    -1,0,0: 0.333
    -1,0,-1: 0.167
    -1,0,1: 0.083
    0,-1,1: 0.083
  action_median:
    delta_u_px: 26.17
    delta_v_px: 3.28
    delta_z: 0.00365
    lateral_px: 39.69
  duration_median_s: 1.865
  prototype:
    speed_mean: 0.2712
    speed_peak: 0.2314
    speed_var: 0.0743
    acc_mean: 0.1417
    acc_peak: 0.0579
    tip_visible_frac: 0.0018
    sdef_mean: -0.0253
    sdef_peak: -0.0396
    sdef_var: -0.0093
    sdef_energy: 0.1083
    depth_dir: 0.4311
    depth_abs_dlogz: -0.1214
    depth_rate_mean: 0.2354
    duration: -0.0036
    delta_u: 0.198
    delta_v: 0.1276
    delta_z: 0.036
- id: 5
  cluster: C6
  size: 13
  name: stable_hold#3
  base_name: stable_hold
  dominant_type: interaction
  type_share:
    interaction: 1.0
  direction:
  - 0
  - 0
  - 0
  direction_share:
    0,0,0: 0.538
    0,0,1: 0.308
    0,0,-1: 0.154
  action_median:
    delta_u_px: 0.92
    delta_v_px: 0.48
    delta_z: -0.00151
    lateral_px: 1.7
  duration_median_s: 1.87
  prototype:
    speed_mean: 0.0121
    speed_peak: -0.0288
    speed_var: -0.0095
    acc_mean: 0.7431
    acc_peak: 0.3377
    tip_visible_frac: 0.0
    sdef_mean: -0.0286
    sdef_peak: -0.0962
    sdef_var: -0.0316
    sdef_energy: -0.0496
    duration: 0.0614
    delta_u: 0.0062
    delta_v: 0.0029
    delta_z: -0.0389
- id: 6
  cluster: C7
  size: 9
  name: visibility_mild_retreat
  base_name: visibility_mild_retreat
  dominant_type: visibility
  type_share:
    visibility: 1.0
  direction:
  - 0
  - 0
  - -1
  direction_share:
    0,0,-1: 0.778
    -1,0,-1: 0.111
    0,0,0: 0.111
  action_median:
    delta_u_px: 2.05
    delta_v_px: -0.14
    delta_z: 0.01208
    lateral_px: 3.89
  duration_median_s: 4.14
  prototype:
    f_q10: 0.337
    f_q50: 0.2774
    f_q90: -0.1481
    c_q10: 0.0504
    c_q50: 0.0865
    c_q90: -0.0715
    v_min: 0.2942
    scont_q50: 0.0
    scont_q90: 0.0
    scont_max: -0.0438
    duration: 0.4353
    delta_u: 0.0184
    delta_v: 0.0178
    delta_z: 0.1334
- id: 7
  cluster: C8
  size: 23
  name: depth_approach#2
  base_name: depth_approach
  dominant_type: depth
  type_share:
    depth: 1.0
  direction:
  - 0
  - 0
  - 1
  direction_share:
    0,0,1: 1.0
  action_median:
    delta_u_px: 5.9
    delta_v_px: 3.18
    delta_z: -0.0201
    lateral_px: 7.95
  duration_median_s: 1.6
  prototype:
    speed_mean: -0.1003
    speed_peak: -0.0064
    speed_var: -0.0089
    acc_mean: -0.0675
    acc_peak: -0.0634
    tip_visible_frac: 0.0
    depth_dir: -0.6112
    depth_abs_dlogz: 0.0109
    depth_rate_mean: -0.311
    duration: 0.0034
    delta_u: 0.0684
    delta_v: 0.0751
    delta_z: -0.3626
- id: 8
  cluster: C9
  size: 10
  name: depth_withdrawal
  base_name: depth_withdrawal
  dominant_type: depth
  type_share:
    depth: 0.8
    contamination: 0.2
  direction:
  - 0
  - 0
  - -1
  direction_share:
    0,0,-1: 0.5
    1,-1,-1: 0.2
    0,-1,-1: 0.1
    -1,-1,0: 0.1
    0,-1,0: 0.1
  action_median:
    delta_u_px: -15.14
    delta_v_px: 22.6
    delta_z: 0.04624
    lateral_px: 42.85
  duration_median_s: 3.07
  prototype:
    speed_mean: 0.0387
    speed_peak: 0.045
    speed_var: 0.0096
    acc_mean: -0.0474
    acc_peak: -0.0255
    tip_visible_frac: 0.0
    depth_dir: 0.2781
    depth_abs_dlogz: 0.1895
    depth_rate_mean: 0.1509
    f_q10: -0.1303
    f_q50: -0.1562
    f_q90: 0.2743
    c_q10: -0.263
    c_q50: -0.2546
    c_q90: 0.2978
    v_min: -0.1754
    scont_q50: 0.0
    scont_q90: 0.2329
    scont_max: 0.3838
    duration: 0.1691
    delta_u: -0.0965
    delta_v: 0.2632
    delta_z: 0.2475
- id: 9
  cluster: C10
  size: 9
  name: depth_withdrawal#2
  base_name: depth_withdrawal
  dominant_type: depth
  type_share:
    depth: 0.889
    interaction: 0.111
  direction:
  - 0
  - 0
  - -1
  direction_share:
    0,0,-1: 1.0
  action_median:
    delta_u_px: -0.5
    delta_v_px: -2.16
    delta_z: 0.01567
    lateral_px: 5.33
  duration_median_s: 1.47
  prototype:
    speed_mean: -0.0324
    speed_peak: 0.0021
    speed_var: 0.0238
    acc_mean: 0.0437
    acc_peak: 0.117
    tip_visible_frac: -0.3915
    sdef_mean: -0.136
    sdef_peak: -0.0811
    sdef_var: 0.0102
    sdef_energy: -0.1308
    depth_dir: 0.3603
    depth_abs_dlogz: -0.0367
    depth_rate_mean: 0.2654
    duration: -0.0413
    delta_u: 0.0062
    delta_v: 0.003
    delta_z: 0.2016
- id: 10
  cluster: C11
  size: 9
  name: depth_approach#3
  base_name: depth_approach
  dominant_type: interaction
  type_share:
    interaction: 0.778
    contamination: 0.222
  direction:
  - 0
  - 0
  - 1
  direction_share:
    0,0,1: 0.778
    1,-1,-1: 0.222
  action_median:
    delta_u_px: 1.29
    delta_v_px: 0.57
    delta_z: -0.00969
    lateral_px: 4.23
  duration_median_s: 1.8
  prototype:
    speed_mean: -0.1305
    speed_peak: -0.2029
    speed_var: -0.1045
    acc_mean: -0.1496
    acc_peak: -0.1589
    tip_visible_frac: 0.0
    sdef_mean: -0.3332
    sdef_peak: -0.0273
    sdef_var: 0.0107
    sdef_energy: -0.3138
    f_q10: -0.108
    f_q50: -0.1233
    f_q90: 0.1944
    c_q10: -0.2009
    c_q50: -0.1899
    c_q90: 0.1073
    v_min: -0.1438
    scont_q50: 0.0
    scont_q90: 0.3419
    scont_max: 0.3419
    duration: 0.0165
    delta_u: -0.0063
    delta_v: 0.069
    delta_z: -0.1717
- id: 11
  cluster: C12
  size: 15
  name: depth_withdrawal#3
  base_name: depth_withdrawal
  dominant_type: depth
  type_share:
    depth: 0.933
    interaction: 0.067
  direction:
  - 0
  - 0
  - -1
  direction_share:
    0,0,-1: 0.8
    0,1,0: 0.067
    0,1,-1: 0.067
    -1,0,-1: 0.067
  action_median:
    delta_u_px: -1.35
    delta_v_px: -7.06
    delta_z: 0.01257
    lateral_px: 10.02
  duration_median_s: 1.47
  prototype:
    speed_mean: -0.1027
    speed_peak: 0.0433
    speed_var: 0.0089
    acc_mean: -0.0945
    acc_peak: -0.12
    tip_visible_frac: 0.0
    sdef_mean: -0.2807
    sdef_peak: -0.3029
    sdef_var: -0.1697
    sdef_energy: -0.3427
    depth_dir: 0.491
    depth_abs_dlogz: -0.1306
    depth_rate_mean: 0.2619
    duration: -0.0493
    delta_u: -0.0123
    delta_v: -0.1991
    delta_z: 0.2016
direction_convention: 'camera command: +u view right, +v view down, +z advance; d = -sign(Delta) outside the deadbands'
deadbands:
  du_px: 15.0
  dv_px: 15.0
  dz_m: 0.004
  dz_rel: 0.04
provenance:
  code_version: ffe344341c6b8c32b087834bc452149d6a9f8902
  events_files:
  - /tmp/lapcam_procedures/tune
  procedures:
  - proc_0000
  - proc_0001
  - proc_0002
  - proc_0003
  params:
    graph:
      delta_t: 0.5
      delta_ovl: 0.1
      knn: 20
      min_shared_dims: 3
      eps: 1.0e-09
      group_weights:
        kin: 0.3
        bio: 0.3
        nav: 0.3
        vis: 0.3
        time: 0.3
        act: 3.0
      type_weight: 2.0
      action_encoding: soft_direction
      context_weight: 2.0
      context_pad_s: 1.0
    wsbgc:
      n_clusters: 12
      mu: 0.5
      lam: 0.5
      alpha: 0.05
      se_iters: 200
      embed_dim: 16
      hidden_dim: 32
      gaae_layers: 1
      gaae_epochs: 100
      gaae_lr: 0.01
      gaae_max_degree: 10
      gaae_tol: 0.0
      neg_ratio: 1.0
      embed_knn: 20
      embed_mix: 0.5
      w_edge: 1.0
      w_agree: 1.0
      w_zero: 1.0
      nmf_iters: 300
      nmf_tol: 0.0001
      nmf_restarts: 1
      temporal_weight: 0.0
      use_self_expression: true
      use_embedding: true
      use_confidence: true
      random_state: 0
    kb:
      lateral_source: pan
      pan_deadband_deg: 2.5
      dz_source: axial
      du_deadband_px: 15.0
      dv_deadband_px: 15.0
      dz_deadband_rel: 0.04
      dz_deadband_m: 0.004
      small_motion_px: 25.0
      composite_ratio: 0.45
    dataset:
      rate_hz: 10.0
      split:
      - 0.7
      - 0.15
      - 0.15
      seed: 0
      balance_zero: true
      frame_size:
      - 0
      - 0
  events: 161
  kb_hash: 706f2c9f67d0b7de
