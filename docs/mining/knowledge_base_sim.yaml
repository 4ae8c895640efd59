format: lapcam-strategy-kb/1
n_clusters: 12
strategies:
- id: 0
  cluster: C1
  size: 28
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
    0,0,1: 0.929
    1,0,1: 0.071
  action_median:
    delta_u_px: 5.41
    delta_v_px: 1.5
    delta_z: -0.02378
    lateral_px: 9.17
  duration_median_s: 2.235
  prototype:
    speed_mean: -0.0723
    speed_peak: 0.0004
    speed_var: 0.0007
    acc_mean: -0.0465
    acc_peak: -0.0111
    tip_visible_frac: 0.0
    depth_dir: -0.5479
    depth_abs_dlogz: 0.0202
    depth_rate_mean: -0.3043
    duration: 0.0944
    delta_u: 0.0548
    delta_v: 0.0183
    delta_z: -0.3823
- id: 1
  cluster: C2
  size: 16
  name: depth_withdrawal
  base_name: depth_withdrawal
  dominant_type: depth
  type_share:
    depth: 1.0
  direction:
  - 0
  - 0
  - -1
  direction_share:
    0,0,-1: 0.938
    0,1,-1: 0.062
  action_median:
    delta_u_px: -4.3
    delta_v_px: -2.78
    delta_z: 0.01741
    lateral_px: 14.39
  duration_median_s: 1.765
  prototype:
    speed_mean: -0.1205
    speed_peak: 0.004
    speed_var: 0.021
    acc_mean: -0.0873
    acc_peak: -0.085
    tip_visible_frac: 0.0
    depth_dir: 0.4822
    depth_abs_dlogz: -0.0904
    depth_rate_mean: 0.2528
    duration: 0.0524
    delta_u: -0.0586
    delta_v: -0.1295
    delta_z: 0.236
- id: 2
  cluster: C3
  size: 11
  name: depth_approach#2
  base_name: depth_approach
  dominant_type: interaction
  type_share:
    interaction: 1.0
  direction:
  - 0
  - 0
  - 1
  direction_share:
    0,0,1: 0.909
    0,-1,1: 0.091
  action_median:
    delta_u_px: 2.44
    delta_v_px: 0.46
    delta_z: -0.00991
    lateral_px: 3.73
  duration_median_s: 1.66
  prototype:
    speed_mean: -0.0877
    speed_peak: -0.0848
    speed_var: -0.0385
    acc_mean: -0.0636
    acc_peak: -0.0819
    tip_visible_frac: 0.0
    sdef_mean: -0.1528
    sdef_peak: -0.0416
    sdef_var: -0.012
    sdef_energy: -0.1879
    duration: -0.0204
    delta_u: 0.003
    delta_v: 0.0493
    delta_z: -0.2608
- id: 3
  cluster: C4
  size: 22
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
    0,0,0: 1.0
  action_median:
    delta_u_px: 0.03
    delta_v_px: 0.01
    delta_z: 0.00022
    lateral_px: 0.2
  duration_median_s: 1.13
  prototype:
    speed_mean: -0.5075
    speed_peak: -0.4332
    speed_var: -0.1075
    acc_mean: -0.1877
    acc_peak: -0.1869
    tip_visible_frac: 0.0003
    sdef_mean: -0.2154
    sdef_peak: -0.1145
    sdef_var: -0.0468
    sdef_energy: -0.3896
    duration: -0.1977
    delta_u: -0.0277
    delta_v: -0.0479
    delta_z: 0.0129
- id: 4
  cluster: C5
  size: 25
  name: stable_hold#2
  base_name: stable_hold
  dominant_type: interaction
  type_share:
    interaction: 0.72
    depth: 0.28
  direction:
  - 0
  - 0
  - 0
  direction_share:
    0,0,-1: 0.44
    0,0,0: 0.44
    0,0,1: 0.12
  action_median:
    delta_u_px: 0.56
    delta_v_px: 0.02
    delta_z: -3.0e-05
    lateral_px: 2.35
  duration_median_s: 1.54
  prototype:
    speed_mean: -0.0616
    speed_peak: -0.0173
    speed_var: 0.0028
    acc_mean: 0.152
    acc_peak: 0.2531
    tip_visible_frac: -0.0464
    sdef_mean: -0.0664
    sdef_peak: -0.0451
    sdef_var: 0.0001
    sdef_energy: -0.06
    depth_dir: 0.3893
    depth_abs_dlogz: -0.0579
    depth_rate_mean: 0.2757
    duration: 0.0062
    delta_u: 0.0072
    delta_v: 0.0074
    delta_z: 0.0087
- id: 5
  cluster: C6
  size: 8
  name: horizontal_tracking
  base_name: horizontal_tracking
  dominant_type: depth
  type_share:
    depth: 0.75
    interaction: 0.125
    contamination: 0.125
  direction:
  - 1
  - 0
  - 0
  direction_share:
    1,0,0: 0.625
    0,0,-1: 0.375
  action_median:
    delta_u_px: -39.49
    delta_v_px: -1.7
    delta_z: -0.00761
    lateral_px: 42.27
  duration_median_s: 1.605
  prototype:
    speed_mean: 0.35
    speed_peak: 0.1353
    speed_var: -0.0047
    acc_mean: -0.0526
    acc_peak: -0.0122
    tip_visible_frac: -0.01
    sdef_mean: 0.0101
    sdef_peak: 0.0262
    sdef_var: 0.0159
    sdef_energy: 0.0761
    depth_dir: -0.3222
    depth_abs_dlogz: -0.0551
    depth_rate_mean: -0.1601
    f_q10: -0.1599
    f_q50: -0.1936
    f_q90: 0.2889
    c_q10: -0.2819
    c_q50: -0.2739
    c_q90: 0.3127
    v_min: -0.1979
    scont_q50: 0.0
    scont_q90: 0.118
    scont_max: 0.407
    duration: -0.009
    delta_u: -0.3446
    delta_v: -0.0102
    delta_z: -0.0592
- id: 6
  cluster: C7
  size: 7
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
    0,0,0: 0.429
    -1,0,0: 0.286
    -1,0,1: 0.143
    0,0,1: 0.143
  action_median:
    delta_u_px: 39.87
    delta_v_px: 0.85
    delta_z: 0.00045
    lateral_px: 39.87
  duration_median_s: 1.46
  prototype:
    speed_mean: 0.3889
    speed_peak: 0.3325
    speed_var: 0.2794
    acc_mean: 0.107
    acc_peak: 0.0524
    tip_visible_frac: 0.0002
    sdef_mean: 0.2343
    sdef_peak: 0.3435
    sdef_var: 0.1909
    sdef_energy: 0.2592
    duration: -0.0
    delta_u: 0.2215
    delta_v: -0.0317
    delta_z: 0.0002
- id: 7
  cluster: C8
  size: 7
  name: global_workspace_transition
  base_name: global_workspace_transition
  dominant_type: depth
  type_share:
    depth: 1.0
  direction:
  - -1
  - -1
  - -1
  direction_share:
    1,-1,-1: 0.286
    -1,1,1: 0.286
    0,-1,-1: 0.143
    -1,-1,0: 0.143
    0,-1,0: 0.143
  action_median:
    delta_u_px: 22.75
    delta_v_px: 33.85
    delta_z: 0.01212
    lateral_px: 75.16
  duration_median_s: 2.53
  prototype:
    speed_mean: -0.0077
    speed_peak: 0.0453
    speed_var: 0.0025
    acc_mean: -0.0386
    acc_peak: -0.0184
    tip_visible_frac: -0.0147
    depth_dir: 0.2518
    depth_abs_dlogz: 0.3068
    depth_rate_mean: 0.0645
    duration: 0.1217
    delta_u: 0.1023
    delta_v: 0.4941
    delta_z: 0.1155
- id: 8
  cluster: C9
  size: 9
  name: stable_hold#4
  base_name: stable_hold
  dominant_type: interaction
  type_share:
    interaction: 0.667
    contamination: 0.333
  direction:
  - 0
  - 0
  - 0
  direction_share:
    0,0,0: 0.667
    1,-1,-1: 0.222
    0,0,-1: 0.111
  action_median:
    delta_u_px: -6.04
    delta_v_px: 23.79
    delta_z: 0.0011
    lateral_px: 24.47
  duration_median_s: 1.33
  prototype:
    speed_mean: 0.1648
    speed_peak: 0.0712
    speed_var: 0.0414
    acc_mean: 0.0794
    acc_peak: -0.0552
    tip_visible_frac: 0.1756
    sdef_mean: -0.1283
    sdef_peak: -0.0666
    sdef_var: -0.0583
    sdef_energy: -0.2027
    f_q10: -0.0892
    f_q50: -0.105
    f_q90: 0.2181
    c_q10: -0.1981
    c_q50: -0.1882
    c_q90: 0.2144
    v_min: -0.1374
    scont_q50: 0.0
    scont_q90: 0.3268
    scont_max: 0.3268
    duration: -0.0187
    delta_u: -0.0545
    delta_v: 0.3681
    delta_z: 0.0147
- id: 9
  cluster: C10
  size: 6
  name: stable_hold#5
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
    delta_u_px: -25.28
    delta_v_px: 13.13
    delta_z: -0.00118
    lateral_px: 33.56
  duration_median_s: 1.495
  prototype:
    speed_mean: 0.2222
    speed_peak: 0.0892
    speed_var: 0.0411
    acc_mean: 0.2627
    acc_peak: 0.1089
    tip_visible_frac: 0.1422
    sdef_mean: -0.0623
    sdef_peak: -0.0667
    sdef_var: -0.0728
    sdef_energy: -0.0712
    duration: -0.0024
    delta_u: -0.5469
    delta_v: 0.2762
    delta_z: -0.0231
- id: 10
  cluster: C11
  size: 33
  name: stable_hold#6
  base_name: stable_hold
  dominant_type: interaction
  type_share:
    interaction: 1.0
  direction:
  - 0
  - 0
  - 0
  direction_share:
    0,0,0: 0.97
    0,1,0: 0.03
  action_median:
    delta_u_px: 0.07
    delta_v_px: -0.09
    delta_z: 0.00017
    lateral_px: 0.42
  duration_median_s: 1.34
  prototype:
    speed_mean: 0.1552
    speed_peak: 0.146
    speed_var: 0.0321
    acc_mean: 0.0931
    acc_peak: 0.1222
    tip_visible_frac: 0.0002
    sdef_mean: 0.3344
    sdef_peak: 0.3169
    sdef_var: 0.1739
    sdef_energy: 0.2829
    duration: -0.011
    delta_u: -0.0033
    delta_v: -0.0316
    delta_z: -0.0
- id: 11
  cluster: C12
  size: 14
  name: visibility_mild_retreat
  base_name: visibility_mild_retreat
  dominant_type: visibility
  type_share:
    visibility: 0.643
    depth: 0.286
    interaction: 0.071
  direction:
  - 0
  - 0
  - -1
  direction_share:
    0,0,-1: 0.571
    -1,0,-1: 0.286
    -1,0,0: 0.071
    0,0,0: 0.071
  action_median:
    delta_u_px: 3.23
    delta_v_px: 0.32
    delta_z: 0.0136
    lateral_px: 10.06
  duration_median_s: 3.135
  prototype:
    speed_mean: 0.2377
    speed_peak: 0.1671
    speed_var: 0.0344
    acc_mean: 0.0171
    acc_peak: -0.0369
    tip_visible_frac: 0.0
    sdef_mean: -0.4672
    sdef_peak: -0.1559
    sdef_var: -0.0567
    sdef_energy: -0.5795
    depth_dir: 0.4047
    depth_abs_dlogz: -0.0484
    depth_rate_mean: 0.2253
    f_q10: 0.3348
    f_q50: 0.2683
    f_q90: -0.1472
    c_q10: 0.0454
    c_q50: 0.078
    c_q90: -0.0701
    v_min: 0.2864
    scont_q50: 0.0
    scont_q90: 0.0
    scont_max: -0.0429
    duration: 0.2483
    delta_u: 0.0315
    delta_v: 0.0153
    delta_z: 0.1564
direction_convention: 'camera command: +u view right, +v view down, +z advance; d = -sign(Delta) outside the deadbands'
deadbands:
  du_px: 15.0
  dv_px: 15.0
  dz_m: 0.004
  dz_rel: 0.04
provenance:
  code_version: 81a3398c275a8574f02d0fb2e6ac938b46864524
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
  events: 186
  kb_hash: 9d31de2ca5a12ebe
