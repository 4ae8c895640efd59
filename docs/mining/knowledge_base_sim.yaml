format: lapcam-strategy-kb/1
n_clusters: 12
strategies:
- id: 0
  cluster: C1
  size: 11
  name: global_workspace_transition
  base_name: global_workspace_transition
  dominant_type: depth
  type_share:
    depth: 0.636
    contamination: 0.364
  direction:
  - 1
  - 0
  - -1
  direction_share:
    0,0,-1: 0.364
    1,0,0: 0.273
    1,-1,-1: 0.182
    1,0,-1: 0.182
  action_median:
    delta_u_px: -35.47
    delta_v_px: -12.78
    delta_z: 0.04876
    lateral_px: 36.54
  duration_median_s: 4.74
  prototype:
    speed_mean: -0.0436
    speed_peak: -0.0093
    speed_var: -0.0152
    acc_mean: -0.0819
    acc_peak: -0.0791
    tip_visible_frac: -0.1107
    depth_dir: 0.01
    depth_abs_dlogz: 0.0867
    depth_rate_mean: 0.0446
    f_q10: -0.0948
    f_q50: -0.1075
    f_q90: 0.2242
    c_q10: -0.1773
    c_q50: -0.187
    c_q90: 0.2161
    v_min: -0.1283
    scont_q50: 0.0
    scont_q90: 0.3002
    scont_max: 0.3002
    duration: 0.3573
    delta_u: -0.181
    delta_v: -0.1264
    delta_z: 0.2495
- id: 1
  cluster: C2
  size: 15
  name: depth_approach
  base_name: depth_approach
  dominant_type: interaction
  type_share:
    interaction: 1.0
  direction:
  - 0
  - 0
  - 1
  direction_share:
    0,0,1: 0.8
    0,0,0: 0.133
    0,-1,1: 0.067
  action_median:
    delta_u_px: 1.75
    delta_v_px: 0.33
    delta_z: -0.01016
    lateral_px: 5.08
  duration_median_s: 1.53
  prototype:
    speed_mean: 0.0044
    speed_peak: -0.058
    speed_var: -0.0046
    acc_mean: 0.0208
    acc_peak: -0.007
    tip_visible_frac: 0.0
    sdef_mean: -0.0669
    sdef_peak: -0.0363
    sdef_var: -0.0132
    sdef_energy: -0.0554
    duration: 0.0
    delta_u: 0.0076
    delta_v: 0.0263
    delta_z: -0.1801
- id: 2
  cluster: C3
  size: 23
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
    0,0,-1: 0.957
    0,1,-1: 0.043
  action_median:
    delta_u_px: -0.87
    delta_v_px: -1.37
    delta_z: 0.015
    lateral_px: 8.2
  duration_median_s: 1.54
  prototype:
    speed_mean: -0.1978
    speed_peak: -0.0711
    speed_var: -0.0
    acc_mean: -0.119
    acc_peak: -0.0867
    tip_visible_frac: 0.0
    depth_dir: 0.037
    depth_abs_dlogz: -0.0321
    depth_rate_mean: 0.1348
    duration: 0.0155
    delta_u: -0.0423
    delta_v: -0.0247
    delta_z: 0.2916
- id: 3
  cluster: C4
  size: 8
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
    0,1,1: 0.5
    0,0,1: 0.25
    1,0,1: 0.25
  action_median:
    delta_u_px: -4.04
    delta_v_px: -29.88
    delta_z: -0.02395
    lateral_px: 47.32
  duration_median_s: 3.07
  prototype:
    speed_mean: 0.187
    speed_peak: 0.1083
    speed_var: 0.0463
    acc_mean: 0.0465
    acc_peak: 0.0702
    tip_visible_frac: 0.0107
    depth_dir: -0.6825
    depth_abs_dlogz: -0.0255
    depth_rate_mean: -0.3112
    duration: 0.1871
    delta_u: -0.0147
    delta_v: -0.2656
    delta_z: -0.1996
- id: 4
  cluster: C5
  size: 15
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
    0,0,0: 0.6
    0,0,-1: 0.133
    0,1,0: 0.133
    0,1,-1: 0.067
    0,1,1: 0.067
  action_median:
    delta_u_px: -0.65
    delta_v_px: -30.98
    delta_z: -0.00107
    lateral_px: 34.33
  duration_median_s: 1.47
  prototype:
    speed_mean: 0.3478
    speed_peak: 0.1524
    speed_var: 0.097
    acc_mean: 0.1163
    acc_peak: 0.0314
    tip_visible_frac: 0.0084
    sdef_mean: 0.2279
    sdef_peak: 0.379
    sdef_var: 0.2543
    sdef_energy: 0.1754
    duration: -0.0029
    delta_u: -0.0182
    delta_v: -0.2783
    delta_z: -0.0078
- id: 5
  cluster: C6
  size: 27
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
    delta_u_px: -0.07
    delta_v_px: -0.01
    delta_z: 4.0e-05
    lateral_px: 0.33
  duration_median_s: 1.14
  prototype:
    speed_mean: -0.3902
    speed_peak: -0.389
    speed_var: -0.1548
    acc_mean: -0.1479
    acc_peak: -0.2319
    tip_visible_frac: 0.0544
    sdef_mean: -0.1297
    sdef_peak: -0.0889
    sdef_var: -0.019
    sdef_energy: -0.3532
    duration: -0.2242
    delta_u: -0.0034
    delta_v: 0.0733
    delta_z: -0.0024
- id: 6
  cluster: C7
  size: 22
  name: stable_hold#3
  base_name: stable_hold
  dominant_type: interaction
  type_share:
    interaction: 0.818
    depth: 0.182
  direction:
  - 0
  - 0
  - 0
  direction_share:
    0,0,0: 0.545
    0,0,-1: 0.273
    0,0,1: 0.136
    0,-1,-1: 0.045
  action_median:
    delta_u_px: 0.16
    delta_v_px: 0.53
    delta_z: -0.00033
    lateral_px: 1.45
  duration_median_s: 1.8
  prototype:
    speed_mean: -0.0741
    speed_peak: -0.0578
    speed_var: -0.0046
    acc_mean: 0.0845
    acc_peak: 0.2413
    tip_visible_frac: -0.0069
    sdef_mean: -0.1267
    sdef_peak: -0.053
    sdef_var: -0.0097
    sdef_energy: -0.0973
    depth_dir: 0.0231
    depth_abs_dlogz: 0.0387
    depth_rate_mean: 0.1473
    duration: 0.0176
    delta_u: -0.0079
    delta_v: 0.0517
    delta_z: 0.0004
- id: 7
  cluster: C8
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
    0,0,-1: 0.444
    0,0,0: 0.333
    0,-1,-1: 0.111
    -1,-1,-1: 0.111
  action_median:
    delta_u_px: -0.22
    delta_v_px: 10.27
    delta_z: 0.00854
    lateral_px: 12.34
  duration_median_s: 4.2
  prototype:
    f_q10: 0.3027
    f_q50: 0.237
    f_q90: -0.0886
    c_q10: 0.0745
    c_q50: 0.058
    c_q90: -0.0158
    v_min: 0.3143
    scont_q50: 0.0
    scont_q90: -0.0405
    scont_max: -0.0405
    duration: 0.4654
    delta_u: -0.0043
    delta_v: 0.0737
    delta_z: 0.0904
- id: 8
  cluster: C9
  size: 25
  name: stable_hold#4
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
    delta_u_px: 0.02
    delta_v_px: -0.0
    delta_z: 0.00019
    lateral_px: 0.21
  duration_median_s: 1.33
  prototype:
    speed_mean: 0.2335
    speed_peak: 0.0783
    speed_var: 0.0018
    acc_mean: 0.1714
    acc_peak: 0.1521
    tip_visible_frac: 0.0
    sdef_mean: 0.367
    sdef_peak: 0.2273
    sdef_var: 0.023
    sdef_energy: 0.3054
    duration: -0.0266
    delta_u: 0.0001
    delta_v: 0.0155
    delta_z: 0.0008
- id: 9
  cluster: C10
  size: 7
  name: horizontal_tracking
  base_name: horizontal_tracking
  dominant_type: depth
  type_share:
    depth: 0.571
    interaction: 0.429
  direction:
  - -1
  - 0
  - 0
  direction_share:
    0,0,0: 0.429
    -1,1,1: 0.286
    -1,0,1: 0.143
    -1,0,-1: 0.143
  action_median:
    delta_u_px: 61.28
    delta_v_px: -19.43
    delta_z: -0.00016
    lateral_px: 66.0
  duration_median_s: 3.13
  prototype:
    speed_mean: 0.1074
    speed_peak: 0.1404
    speed_var: 0.0845
    acc_mean: 0.0062
    acc_peak: 0.0511
    tip_visible_frac: 0.0
    sdef_mean: 0.3468
    sdef_peak: 0.4097
    sdef_var: 0.4271
    sdef_energy: 0.3041
    depth_dir: -0.3143
    depth_abs_dlogz: 0.3811
    depth_rate_mean: -0.2724
    duration: 0.1616
    delta_u: 0.3121
    delta_v: -0.0958
    delta_z: -0.002
- id: 10
  cluster: C11
  size: 21
  name: depth_approach#3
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
    delta_u_px: 6.13
    delta_v_px: 1.62
    delta_z: -0.02882
    lateral_px: 10.02
  duration_median_s: 2.73
  prototype:
    speed_mean: -0.0016
    speed_peak: 0.0009
    speed_var: 0.0027
    acc_mean: -0.0119
    acc_peak: 0.052
    tip_visible_frac: 0.0
    depth_dir: -0.696
    depth_abs_dlogz: 0.0292
    depth_rate_mean: -0.3517
    duration: 0.2348
    delta_u: 0.0503
    delta_v: 0.042
    delta_z: -0.2875
- id: 11
  cluster: C12
  size: 11
  name: global_workspace_transition#2
  base_name: global_workspace_transition
  dominant_type: depth
  type_share:
    depth: 0.909
    interaction: 0.091
  direction:
  - -1
  - -1
  - -1
  direction_share:
    1,-1,-1: 0.182
    -1,0,0: 0.182
    0,-1,-1: 0.182
    0,0,0: 0.182
    -1,-1,0: 0.091
  action_median:
    delta_u_px: 11.43
    delta_v_px: 29.7
    delta_z: 0.01834
    lateral_px: 54.25
  duration_median_s: 1.73
  prototype:
    speed_mean: 0.1821
    speed_peak: 0.1605
    speed_var: 0.0211
    acc_mean: -0.0335
    acc_peak: 0.0672
    tip_visible_frac: -0.0022
    sdef_mean: -0.1314
    sdef_peak: -0.0441
    sdef_var: -0.0014
    sdef_energy: -0.1719
    depth_dir: 0.0208
    depth_abs_dlogz: -0.0569
    depth_rate_mean: 0.058
    duration: 0.0069
    delta_u: 0.0528
    delta_v: 0.2695
    delta_z: 0.2499
direction_convention: 'camera command: +u view right, +v view down, +z advance; d = -sign(Delta) outside the deadbands'
deadbands:
  du_px: 15.0
  dv_px: 15.0
  dz_m: 0.004
  dz_rel: 0.04
provenance:
  code_version: d6074759e96f6d5db7a2f946c68a66f3b2c6daa7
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
  events: 194
  kb_hash: c16915e500933ac8
