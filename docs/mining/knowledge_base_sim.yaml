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
    depth: 0.571
    interaction: 0.429
  direction:
  - 0
  - 0
  - 1
  direction_share:
    0,0,1: 0.571
    -1,1,1: 0.286
    -1,0,1: 0.143
  action_median:
    delta_u_px: 27.19
    delta_v_px: -9.69
    delta_z: -0.02872
    lateral_px: 32.91
  duration_median_s: 2.46
  prototype:
    speed_mean: -0.0061
    speed_peak: 0.1527
    speed_var: 0.0331
    acc_mean: -0.0619
    acc_peak: -0.0421
    tip_visible_frac: -0.013
    sdef_mean: 0.0202
    sdef_peak: -0.0027
    sdef_var: -0.0349
    sdef_energy: 0.0518
    depth_dir: -0.2624
    depth_abs_dlogz: 0.3434
    depth_rate_mean: -0.244
    duration: 0.084
    delta_u: 0.2191
    delta_v: -0.1747
    delta_z: -0.3851
- id: 1
  cluster: C2
  size: 13
  name: depth_withdrawal
  base_name: depth_withdrawal
  dominant_type: depth
  type_share:
    depth: 0.846
    contamination: 0.077
    interaction: 0.077
  direction:
  - 0
  - 0
  - -1
  direction_share:
    0,0,-1: 0.923
    0,1,-1: 0.077
  action_median:
    delta_u_px: -7.16
    delta_v_px: -17.39
    delta_z: 0.02458
    lateral_px: 19.04
  duration_median_s: 2.27
  prototype:
    speed_mean: -0.0555
    speed_peak: 0.0871
    speed_var: 0.0202
    acc_mean: -0.0829
    acc_peak: -0.0794
    tip_visible_frac: -0.0107
    sdef_mean: -0.0696
    sdef_peak: -0.0796
    sdef_var: 0.0044
    sdef_energy: -0.0771
    depth_dir: 0.3269
    depth_abs_dlogz: -0.0436
    depth_rate_mean: 0.258
    f_q10: -0.167
    f_q50: -0.2022
    f_q90: 0.3017
    c_q10: -0.2944
    c_q50: -0.286
    c_q90: 0.3265
    v_min: -0.2066
    scont_q50: 0.0
    scont_q90: 0.1232
    scont_max: 0.425
    duration: 0.0079
    delta_u: -0.0991
    delta_v: -0.2005
    delta_z: 0.2667
- id: 2
  cluster: C3
  size: 21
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
    0,0,0: 0.905
    0,0,1: 0.095
  action_median:
    delta_u_px: 0.16
    delta_v_px: 0.08
    delta_z: 5.0e-05
    lateral_px: 0.42
  duration_median_s: 1.33
  prototype:
    speed_mean: -0.4422
    speed_peak: -0.3699
    speed_var: -0.0639
    acc_mean: -0.1689
    acc_peak: -0.2159
    tip_visible_frac: 0.0134
    sdef_mean: -0.272
    sdef_peak: -0.181
    sdef_var: -0.0726
    sdef_energy: -0.4554
    duration: -0.2022
    delta_u: -0.0063
    delta_v: -0.0674
    delta_z: -0.0055
- id: 3
  cluster: C4
  size: 10
  name: local_workspace_shift
  base_name: local_workspace_shift
  dominant_type: depth
  type_share:
    depth: 0.8
    contamination: 0.2
  direction:
  - 1
  - 0
  - 1
  direction_share:
    1,0,1: 0.6
    1,-1,-1: 0.2
    0,0,1: 0.2
  action_median:
    delta_u_px: -52.61
    delta_v_px: -1.7
    delta_z: -0.01774
    lateral_px: 53.64
  duration_median_s: 1.965
  prototype:
    speed_mean: 0.3147
    speed_peak: 0.1078
    speed_var: 0.0016
    acc_mean: -0.0385
    acc_peak: -0.0045
    tip_visible_frac: -0.0026
    depth_dir: -0.3211
    depth_abs_dlogz: -0.0181
    depth_rate_mean: -0.1864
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
    duration: 0.0122
    delta_u: -0.3878
    delta_v: -0.0042
    delta_z: -0.1636
- id: 4
  cluster: C5
  size: 22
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
    delta_u_px: 6.26
    delta_v_px: 3.01
    delta_z: -0.01936
    lateral_px: 7.68
  duration_median_s: 1.8
  prototype:
    speed_mean: -0.1118
    speed_peak: -0.0159
    speed_var: -0.009
    acc_mean: -0.0731
    acc_peak: -0.0691
    tip_visible_frac: 0.0047
    depth_dir: -0.612
    depth_abs_dlogz: -0.0083
    depth_rate_mean: -0.3102
    duration: 0.0057
    delta_u: 0.076
    delta_v: 0.0683
    delta_z: -0.3671
- id: 5
  cluster: C6
  size: 14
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
    0,0,0: 0.5
    0,0,1: 0.357
    0,0,-1: 0.143
  action_median:
    delta_u_px: 0.9
    delta_v_px: 0.29
    delta_z: -0.00156
    lateral_px: 1.83
  duration_median_s: 1.835
  prototype:
    speed_mean: 0.0065
    speed_peak: -0.0512
    speed_var: -0.0106
    acc_mean: 0.7218
    acc_peak: 0.3349
    tip_visible_frac: 0.0
    sdef_mean: -0.0072
    sdef_peak: -0.0835
    sdef_var: -0.0314
    sdef_energy: 0.0001
    duration: 0.0611
    delta_u: 0.0031
    delta_v: 0.0031
    delta_z: -0.0402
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
    0,0,-1: 0.889
    -1,0,-1: 0.111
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
  size: 12
  name: global_workspace_transition
  base_name: global_workspace_transition
  dominant_type: depth
  type_share:
    depth: 0.75
    interaction: 0.25
  direction:
  - -1
  - 0
  - -1
  direction_share:
    -1,0,-1: 0.5
    0,0,-1: 0.25
    -1,0,0: 0.083
    -1,-1,-1: 0.083
    0,-1,-1: 0.083
  action_median:
    delta_u_px: 39.73
    delta_v_px: 2.14
    delta_z: 0.0113
    lateral_px: 51.79
  duration_median_s: 1.53
  prototype:
    speed_mean: 0.2955
    speed_peak: 0.0921
    speed_var: 0.0051
    acc_mean: -0.0369
    acc_peak: -0.081
    tip_visible_frac: 0.0
    sdef_mean: 0.1836
    sdef_peak: 0.2541
    sdef_var: 0.1306
    sdef_energy: 0.1083
    depth_dir: 0.4311
    depth_abs_dlogz: -0.1214
    depth_rate_mean: 0.2354
    duration: -0.0163
    delta_u: 0.3281
    delta_v: 0.0904
    delta_z: 0.1346
- id: 8
  cluster: C9
  size: 23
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
    0,0,0: 0.957
    0,0,-1: 0.043
  action_median:
    delta_u_px: 0.03
    delta_v_px: -0.01
    delta_z: 0.00025
    lateral_px: 0.29
  duration_median_s: 1.53
  prototype:
    speed_mean: 0.1563
    speed_peak: 0.1054
    speed_var: 0.0226
    acc_mean: 0.0918
    acc_peak: 0.0555
    tip_visible_frac: 0.0063
    sdef_mean: 0.4287
    sdef_peak: 0.4289
    sdef_var: 0.2654
    sdef_energy: 0.2755
    duration: -0.0122
    delta_u: -0.006
    delta_v: -0.0198
    delta_z: -0.0013
- id: 9
  cluster: C10
  size: 8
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
    0,0,1: 0.375
    0,0,0: 0.25
    0,1,0: 0.25
    1,0,1: 0.125
  action_median:
    delta_u_px: 0.54
    delta_v_px: -33.61
    delta_z: -0.00383
    lateral_px: 34.07
  duration_median_s: 1.53
  prototype:
    speed_mean: 0.2731
    speed_peak: 0.1916
    speed_var: 0.1128
    acc_mean: 0.1725
    acc_peak: 0.1141
    tip_visible_frac: 0.0
    sdef_mean: 0.0376
    sdef_peak: 0.1452
    sdef_var: 0.0529
    sdef_energy: 0.0269
    duration: -0.026
    delta_u: -0.0097
    delta_v: -0.4338
    delta_z: -0.0475
- id: 10
  cluster: C11
  size: 12
  name: depth_withdrawal#2
  base_name: depth_withdrawal
  dominant_type: depth
  type_share:
    depth: 0.583
    interaction: 0.333
    contamination: 0.083
  direction:
  - 0
  - 0
  - -1
  direction_share:
    0,0,-1: 0.417
    0,0,0: 0.25
    1,-1,-1: 0.167
    0,-1,-1: 0.083
    0,-1,0: 0.083
  action_median:
    delta_u_px: -11.62
    delta_v_px: 30.36
    delta_z: 0.02861
    lateral_px: 32.21
  duration_median_s: 3.0
  prototype:
    speed_mean: 0.0073
    speed_peak: 0.0514
    speed_var: 0.0191
    acc_mean: -0.0263
    acc_peak: 0.1176
    tip_visible_frac: -0.0077
    sdef_mean: -0.0677
    sdef_peak: -0.0626
    sdef_var: -0.0206
    sdef_energy: 0.1819
    depth_dir: 0.2713
    depth_abs_dlogz: 0.3152
    depth_rate_mean: 0.2231
    f_q10: -0.0936
    f_q50: -0.1101
    f_q90: 0.2469
    c_q10: -0.2315
    c_q50: -0.2232
    c_q90: 0.269
    v_min: -0.1441
    scont_q50: 0.0
    scont_q90: 0.3427
    scont_max: 0.3427
    duration: 0.1936
    delta_u: -0.0896
    delta_v: 0.5111
    delta_z: 0.1848
- id: 11
  cluster: C12
  size: 10
  name: depth_withdrawal#3
  base_name: depth_withdrawal
  dominant_type: depth
  type_share:
    depth: 0.7
    interaction: 0.3
  direction:
  - 0
  - 0
  - -1
  direction_share:
    0,0,-1: 0.8
    0,0,0: 0.2
  action_median:
    delta_u_px: -0.14
    delta_v_px: -1.33
    delta_z: 0.01393
    lateral_px: 4.73
  duration_median_s: 1.5
  prototype:
    speed_mean: -0.0297
    speed_peak: -0.0
    speed_var: 0.025
    acc_mean: 0.1975
    acc_peak: 0.303
    tip_visible_frac: -0.0053
    sdef_mean: -0.136
    sdef_peak: -0.0811
    sdef_var: -0.0012
    sdef_energy: 0.326
    depth_dir: 0.3996
    depth_abs_dlogz: -0.0412
    depth_rate_mean: 0.2728
    duration: -0.0345
    delta_u: -0.0003
    delta_v: -0.0139
    delta_z: 0.1241
direction_convention: 'camera command: +u view right, +v view down, +z advance; d = -sign(Delta) outside the deadbands'
deadbands:
  du_px: 15.0
  dv_px: 15.0
  dz_m: 0.004
  dz_rel: 0.04
provenance:
  code_version: cf71242f7b8409c546f95c2889d5b2d8cefe6901+dirty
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
  kb_hash: 0bf3469062a0f144
