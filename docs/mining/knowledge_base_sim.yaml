format: lapcam-strategy-kb/1
n_clusters: 12
strategies:
- id: 0
  cluster: C1
  size: 9
  name: depth_withdrawal
  base_name: depth_withdrawal
  dominant_type: depth
  type_share:
    depth: 0.667
    interaction: 0.333
  direction:
  - 0
  - 0
  - -1
  direction_share:
    0,0,-1: 0.778
    0,-1,-1: 0.111
    0,0,0: 0.111
  action_median:
    delta_u_px: -4.14
    delta_v_px: -0.58
    delta_z: 0.01017
    lateral_px: 14.35
  duration_median_s: 1.4
  prototype:
    speed_mean: 0.0032
    speed_peak: -0.0614
    speed_var: -0.004
    acc_mean: 0.0747
    acc_peak: -0.0667
    tip_visible_frac: -0.0037
    sdef_mean: -0.0669
    sdef_peak: 0.003
    sdef_var: -0.0962
    sdef_energy: -0.0522
    depth_dir: 0.038
    depth_abs_dlogz: -0.0487
    depth_rate_mean: 0.1075
    duration: 0.0265
    delta_u: -0.0903
    delta_v: 0.0413
    delta_z: 0.1372
- id: 1
  cluster: C2
  size: 9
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
    1,-1,-1: 0.222
    -1,0,0: 0.222
    0,-1,-1: 0.111
    -1,-1,0: 0.111
    -1,-1,-1: 0.111
  action_median:
    delta_u_px: 41.66
    delta_v_px: 28.03
    delta_z: 0.01834
    lateral_px: 54.91
  duration_median_s: 1.73
  prototype:
    speed_mean: 0.182
    speed_peak: 0.1603
    speed_var: 0.0212
    acc_mean: -0.0335
    acc_peak: 0.0792
    tip_visible_frac: -0.0022
    depth_dir: 0.0191
    depth_abs_dlogz: -0.0655
    depth_rate_mean: 0.0608
    duration: 0.0055
    delta_u: 0.5028
    delta_v: 0.2354
    delta_z: 0.2494
- id: 2
  cluster: C3
  size: 24
  name: depth_withdrawal#2
  base_name: depth_withdrawal
  dominant_type: depth
  type_share:
    depth: 1.0
  direction:
  - 0
  - 0
  - -1
  direction_share:
    0,0,-1: 0.875
    0,-1,-1: 0.042
    0,1,-1: 0.042
    -1,0,-1: 0.042
  action_median:
    delta_u_px: -0.76
    delta_v_px: -2.54
    delta_z: 0.01916
    lateral_px: 13.04
  duration_median_s: 2.105
  prototype:
    speed_mean: -0.1546
    speed_peak: -0.0332
    speed_var: 0.0126
    acc_mean: -0.1022
    acc_peak: -0.0796
    tip_visible_frac: 0.0
    depth_dir: 0.0393
    depth_abs_dlogz: 0.0109
    depth_rate_mean: 0.1406
    duration: 0.0756
    delta_u: -0.0408
    delta_v: -0.0429
    delta_z: 0.339
- id: 3
  cluster: C4
  size: 12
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
    0,0,1: 0.75
    0,0,0: 0.25
  action_median:
    delta_u_px: 1.8
    delta_v_px: 0.14
    delta_z: -0.00937
    lateral_px: 2.44
  duration_median_s: 1.37
  prototype:
    speed_mean: -0.147
    speed_peak: -0.1282
    speed_var: -0.05
    acc_mean: -0.1823
    acc_peak: -0.1407
    tip_visible_frac: 0.0066
    sdef_mean: -0.1304
    sdef_peak: -0.0427
    sdef_var: -0.0287
    sdef_energy: -0.3166
    duration: -0.08
    delta_u: 0.0342
    delta_v: 0.0381
    delta_z: -0.2205
- id: 4
  cluster: C5
  size: 28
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
    0,0,1: 0.821
    0,1,1: 0.143
    1,0,1: 0.036
  action_median:
    delta_u_px: 5.72
    delta_v_px: -0.86
    delta_z: -0.02395
    lateral_px: 12.73
  duration_median_s: 2.765
  prototype:
    speed_mean: -0.0002
    speed_peak: 0.0538
    speed_var: 0.0123
    acc_mean: 0.0465
    acc_peak: 0.0637
    tip_visible_frac: 0.0031
    depth_dir: -0.6904
    depth_abs_dlogz: 0.0181
    depth_rate_mean: -0.3325
    duration: 0.188
    delta_u: 0.0501
    delta_v: -0.0051
    delta_z: -0.2109
- id: 5
  cluster: C6
  size: 9
  name: stable_hold
  base_name: stable_hold
  dominant_type: interaction
  type_share:
    interaction: 0.889
    depth: 0.111
  direction:
  - 0
  - 0
  - 0
  direction_share:
    0,0,0: 0.778
    1,0,1: 0.111
    0,0,1: 0.111
  action_median:
    delta_u_px: -1.11
    delta_v_px: 17.57
    delta_z: 0.00014
    lateral_px: 29.1
  duration_median_s: 1.46
  prototype:
    speed_mean: 0.1941
    speed_peak: 0.0739
    speed_var: 0.0355
    acc_mean: 0.0072
    acc_peak: -0.0728
    tip_visible_frac: 0.0187
    sdef_mean: -0.1224
    sdef_peak: -0.0397
    sdef_var: -0.0013
    sdef_energy: -0.122
    depth_dir: -0.7177
    depth_abs_dlogz: -0.0074
    depth_rate_mean: -0.3089
    duration: -0.0166
    delta_u: -0.0672
    delta_v: 0.1529
    delta_z: -0.0167
- id: 6
  cluster: C7
  size: 10
  name: global_workspace_transition#2
  base_name: global_workspace_transition
  dominant_type: depth
  type_share:
    depth: 0.6
    contamination: 0.4
  direction:
  - 1
  - 0
  - -1
  direction_share:
    1,0,0: 0.3
    0,0,-1: 0.3
    1,-1,-1: 0.2
    1,0,-1: 0.2
  action_median:
    delta_u_px: -35.55
    delta_v_px: -11.43
    delta_z: 0.04623
    lateral_px: 41.44
  duration_median_s: 4.37
  prototype:
    speed_mean: -0.0153
    speed_peak: -0.0294
    speed_var: -0.0256
    acc_mean: -0.0767
    acc_peak: -0.0598
    tip_visible_frac: -0.1856
    depth_dir: -0.3243
    depth_abs_dlogz: 0.0176
    depth_rate_mean: -0.0907
    f_q10: -0.0849
    f_q50: -0.098
    f_q90: 0.2044
    c_q10: -0.1844
    c_q50: -0.1931
    c_q90: 0.1585
    v_min: -0.1221
    scont_q50: 0.0
    scont_q90: 0.3287
    scont_max: 0.3287
    duration: 0.3086
    delta_u: -0.1789
    delta_v: -0.0856
    delta_z: 0.2332
- id: 7
  cluster: C8
  size: 24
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
    delta_u_px: -0.01
    delta_v_px: -0.02
    delta_z: 8.0e-05
    lateral_px: 0.3
  duration_median_s: 1.13
  prototype:
    speed_mean: -0.4238
    speed_peak: -0.4
    speed_var: -0.1623
    acc_mean: -0.1566
    acc_peak: -0.2254
    tip_visible_frac: 0.0478
    sdef_mean: -0.1897
    sdef_peak: -0.1124
    sdef_var: -0.0499
    sdef_energy: -0.3053
    duration: -0.2271
    delta_u: 0.0001
    delta_v: -0.035
    delta_z: 0.0001
- id: 8
  cluster: C9
  size: 20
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
    0,0,0: 0.55
    0,0,1: 0.25
    0,0,-1: 0.15
    0,-1,1: 0.05
  action_median:
    delta_u_px: 0.27
    delta_v_px: 0.53
    delta_z: -0.00129
    lateral_px: 1.45
  duration_median_s: 1.8
  prototype:
    speed_mean: -0.0305
    speed_peak: -0.0467
    speed_var: -0.0095
    acc_mean: 0.4191
    acc_peak: 0.2621
    tip_visible_frac: -0.0052
    sdef_mean: -0.0897
    sdef_peak: -0.0383
    sdef_var: -0.0089
    sdef_energy: -0.052
    duration: 0.0164
    delta_u: -0.0001
    delta_v: 0.0547
    delta_z: -0.0334
- id: 9
  cluster: C10
  size: 15
  name: stable_hold#4
  base_name: stable_hold
  dominant_type: interaction
  type_share:
    interaction: 0.8
    depth: 0.2
  direction:
  - 0
  - 0
  - 0
  direction_share:
    0,0,0: 0.533
    -1,1,1: 0.133
    0,1,0: 0.133
    -1,0,1: 0.067
    0,1,-1: 0.067
  action_median:
    delta_u_px: 0.97
    delta_v_px: -33.93
    delta_z: -0.00158
    lateral_px: 43.74
  duration_median_s: 1.67
  prototype:
    speed_mean: 0.3591
    speed_peak: 0.1765
    speed_var: 0.2346
    acc_mean: 0.1163
    acc_peak: 0.0574
    tip_visible_frac: 0.0071
    sdef_mean: 0.253
    sdef_peak: 0.3885
    sdef_var: 0.2959
    sdef_energy: 0.2836
    depth_dir: -0.3173
    depth_abs_dlogz: 0.3819
    depth_rate_mean: -0.3005
    duration: 0.0014
    delta_u: 0.0082
    delta_v: -0.2572
    delta_z: -0.015
- id: 10
  cluster: C11
  size: 25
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
    delta_u_px: 0.02
    delta_v_px: -0.0
    delta_z: 0.00019
    lateral_px: 0.21
  duration_median_s: 1.33
  prototype:
    speed_mean: 0.2335
    speed_peak: 0.0883
    speed_var: 0.0018
    acc_mean: 0.1564
    acc_peak: 0.1499
    tip_visible_frac: 0.0
    sdef_mean: 0.3578
    sdef_peak: 0.2331
    sdef_var: 0.0408
    sdef_energy: 0.3018
    duration: -0.0252
    delta_u: -0.0002
    delta_v: -0.0026
    delta_z: 0.0017
- id: 11
  cluster: C12
  size: 8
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
    0,0,-1: 0.625
    0,-1,-1: 0.125
    -1,-1,-1: 0.125
    0,0,0: 0.125
  action_median:
    delta_u_px: -0.1
    delta_v_px: 6.26
    delta_z: 0.00988
    lateral_px: 9.48
  duration_median_s: 4.73
  prototype:
    f_q10: 0.2574
    f_q50: 0.2237
    f_q90: -0.0945
    c_q10: 0.141
    c_q50: 0.1331
    c_q90: -0.1874
    v_min: 0.2187
    scont_q50: 0.0
    scont_q90: -0.0
    scont_max: -0.0
    duration: 0.6075
    delta_u: 0.0083
    delta_v: 0.1489
    delta_z: 0.107
direction_convention: 'camera command: +u view right, +v view down, +z advance; d = -sign(Delta) outside the deadbands'
deadbands:
  du_px: 15.0
  dv_px: 15.0
  dz_m: 0.004
  dz_rel: 0.04
provenance:
  code_version: e777ef155ef758cc4d89e221ba3904ea001678eb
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
  events: 193
  kb_hash: b4305b1f443e855f
