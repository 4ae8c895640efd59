format: lapcam-strategy-kb/1
n_clusters: 12
strategies:
- id: 0
  cluster: C1
  size: 10
  name: visibility_mild_retreat
  base_name: visibility_mild_retreat
  dominant_type: visibility
  type_share:
    visibility: 0.9
    interaction: 0.1
  direction:
  - 0
  - 0
  - -1
  direction_share:
    0,0,-1: 0.8
    -1,0,0: 0.1
    -1,0,-1: 0.1
  action_median:
    delta_u_px: 1.51
    delta_v_px: 0.74
    delta_z: 0.0109
    lateral_px: 4.2
  duration_median_s: 4.07
  prototype:
    speed_mean: 0.5417
    speed_peak: 0.3882
    speed_var: 0.3441
    acc_mean: 0.1281
    acc_peak: 0.0357
    tip_visible_frac: 0.0045
    sdef_mean: 0.2112
    sdef_peak: 0.4035
    sdef_var: 0.3002
    sdef_energy: 0.1141
    f_q10: 0.297
    f_q50: 0.2593
    f_q90: -0.1508
    c_q10: 0.0474
    c_q50: 0.0703
    c_q90: -0.0578
    v_min: 0.1733
    scont_q50: 0.1098
    scont_q90: -0.0191
    scont_max: -0.0277
    duration: 0.3258
    delta_u: 0.0215
    delta_v: 0.0101
    delta_z: 0.1127
- id: 1
  cluster: C2
  size: 8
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
    0,0,-1: 0.875
    -1,0,-1: 0.125
  action_median:
    delta_u_px: 0.08
    delta_v_px: -1.5
    delta_z: 0.015
    lateral_px: 5.37
  duration_median_s: 1.27
  prototype:
    speed_mean: -0.0533
    speed_peak: -0.0047
    speed_var: 0.0132
    acc_mean: 0.0592
    acc_peak: 0.1482
    tip_visible_frac: -0.4513
    depth_dir: 0.0315
    depth_abs_dlogz: -0.0255
    depth_rate_mean: 0.1704
    duration: -0.0516
    delta_u: 0.0059
    delta_v: 0.0115
    delta_z: 0.2049
- id: 2
  cluster: C3
  size: 9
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
    0,-1,0: 0.444
    0,0,0: 0.444
    1,0,0: 0.111
  action_median:
    delta_u_px: -1.82
    delta_v_px: 11.46
    delta_z: -0.00019
    lateral_px: 23.89
  duration_median_s: 2.07
  prototype:
    speed_mean: 0.0924
    speed_peak: -0.0404
    speed_var: 0.0041
    acc_mean: 0.1343
    acc_peak: 0.1778
    tip_visible_frac: 0.0101
    sdef_mean: -0.1156
    sdef_peak: -0.0848
    sdef_var: -0.0172
    sdef_energy: 0.1533
    duration: 0.1963
    delta_u: -0.0392
    delta_v: 0.4982
    delta_z: -0.0162
- id: 3
  cluster: C4
  size: 8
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
    0,0,0: 0.125
    -1,0,1: 0.125
  action_median:
    delta_u_px: 1.7
    delta_v_px: 0.45
    delta_z: -0.0115
    lateral_px: 3.97
  duration_median_s: 1.765
  prototype:
    speed_mean: 0.0009
    speed_peak: -0.1765
    speed_var: -0.094
    acc_mean: 0.0823
    acc_peak: 0.0297
    tip_visible_frac: 0.0
    sdef_mean: -0.1713
    sdef_peak: -0.003
    sdef_var: 0.0083
    sdef_energy: -0.1134
    duration: -0.0102
    delta_u: -0.0025
    delta_v: -0.0026
    delta_z: -0.1831
- id: 4
  cluster: C5
  size: 27
  name: stable_hold#2
  base_name: stable_hold
  dominant_type: interaction
  type_share:
    interaction: 0.926
    depth: 0.074
  direction:
  - 0
  - 0
  - 0
  direction_share:
    0,0,0: 0.815
    -1,1,1: 0.074
    0,1,0: 0.074
    0,1,1: 0.037
  action_median:
    delta_u_px: 0.02
    delta_v_px: -0.07
    delta_z: 0.00013
    lateral_px: 0.42
  duration_median_s: 1.47
  prototype:
    speed_mean: 0.1993
    speed_peak: 0.117
    speed_var: 0.0182
    acc_mean: 0.0964
    acc_peak: 0.057
    tip_visible_frac: 0.0048
    sdef_mean: 0.418
    sdef_peak: 0.4213
    sdef_var: 0.2164
    sdef_energy: 0.1929
    depth_dir: -0.3858
    depth_abs_dlogz: 0.3471
    depth_rate_mean: -0.2743
    duration: -0.0018
    delta_u: -0.0011
    delta_v: -0.0229
    delta_z: -0.0025
- id: 5
  cluster: C6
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
    0,0,1: 0.739
    -1,0,1: 0.13
    -1,-1,1: 0.087
    0,-1,1: 0.043
  action_median:
    delta_u_px: 6.82
    delta_v_px: 2.79
    delta_z: -0.02008
    lateral_px: 7.97
  duration_median_s: 2.0
  prototype:
    speed_mean: -0.0823
    speed_peak: -0.0021
    speed_var: -0.0045
    acc_mean: -0.0593
    acc_peak: -0.0324
    tip_visible_frac: 0.0
    depth_dir: -0.7885
    depth_abs_dlogz: 0.0331
    depth_rate_mean: -0.3109
    duration: 0.0091
    delta_u: 0.0687
    delta_v: 0.0383
    delta_z: -0.257
- id: 6
  cluster: C7
  size: 14
  name: global_workspace_transition
  base_name: global_workspace_transition
  dominant_type: depth
  type_share:
    depth: 0.643
    interaction: 0.286
    contamination: 0.071
  direction:
  - 0
  - 1
  - -1
  direction_share:
    0,1,-1: 0.286
    0,0,-1: 0.214
    1,1,-1: 0.214
    0,1,0: 0.143
    1,0,0: 0.071
  action_median:
    delta_u_px: -7.03
    delta_v_px: -16.47
    delta_z: 0.02186
    lateral_px: 29.72
  duration_median_s: 1.935
  prototype:
    speed_mean: 0.099
    speed_peak: 0.166
    speed_var: 0.0301
    acc_mean: -0.0358
    acc_peak: -0.0378
    tip_visible_frac: -0.0119
    sdef_mean: 0.0615
    sdef_peak: 0.1689
    sdef_var: 0.1601
    sdef_energy: -0.0214
    depth_dir: 0.0188
    depth_abs_dlogz: 0.0749
    depth_rate_mean: 0.1829
    f_q10: -0.1737
    f_q50: -0.1895
    f_q90: 0.3155
    c_q10: -0.2999
    c_q50: -0.2844
    c_q90: 0.3413
    v_min: -0.2157
    scont_q50: 0.1055
    scont_q90: 0.1454
    scont_max: 0.1389
    duration: -0.0155
    delta_u: -0.1103
    delta_v: -0.2966
    delta_z: 0.2919
- id: 7
  cluster: C8
  size: 11
  name: local_workspace_shift
  base_name: local_workspace_shift
  dominant_type: depth
  type_share:
    depth: 0.727
    contamination: 0.273
  direction:
  - 1
  - 0
  - -1
  direction_share:
    1,-1,-1: 0.364
    0,0,-1: 0.364
    1,0,-1: 0.182
    0,-1,-1: 0.091
  action_median:
    delta_u_px: -16.45
    delta_v_px: 12.29
    delta_z: 0.04919
    lateral_px: 20.54
  duration_median_s: 3.6
  prototype:
    speed_mean: -0.0294
    speed_peak: 0.0933
    speed_var: 0.0241
    acc_mean: -0.0708
    acc_peak: -0.0352
    tip_visible_frac: -0.0143
    depth_dir: 0.0361
    depth_abs_dlogz: 0.225
    depth_rate_mean: 0.175
    f_q10: -0.0908
    f_q50: -0.0918
    f_q90: 0.2056
    c_q10: -0.2113
    c_q50: -0.1918
    c_q90: 0.2042
    v_min: -0.1405
    scont_q50: -0.0327
    scont_q90: 0.2076
    scont_max: 0.2067
    duration: 0.2849
    delta_u: -0.1343
    delta_v: 0.2463
    delta_z: 0.2814
- id: 8
  cluster: C9
  size: 15
  name: local_workspace_shift#2
  base_name: local_workspace_shift
  dominant_type: depth
  type_share:
    depth: 0.8
    interaction: 0.2
  direction:
  - -1
  - 0
  - -1
  direction_share:
    -1,0,-1: 0.4
    0,0,-1: 0.267
    -1,-1,-1: 0.133
    -1,0,0: 0.067
    0,-1,-1: 0.067
  action_median:
    delta_u_px: 20.1
    delta_v_px: 1.82
    delta_z: 0.00802
    lateral_px: 20.41
  duration_median_s: 1.0
  prototype:
    speed_mean: 0.3065
    speed_peak: 0.0478
    speed_var: 0.0031
    acc_mean: -0.0317
    acc_peak: -0.0885
    tip_visible_frac: 0.0
    sdef_mean: -0.0249
    sdef_peak: -0.0484
    sdef_var: 0.0035
    sdef_energy: -0.005
    depth_dir: 0.0393
    depth_abs_dlogz: -0.1647
    depth_rate_mean: 0.1415
    duration: -0.1509
    delta_u: 0.3156
    delta_v: 0.0772
    delta_z: 0.1393
- id: 9
  cluster: C10
  size: 14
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
    0,0,0: 0.5
    0,0,-1: 0.214
    0,0,1: 0.214
    -1,0,1: 0.071
  action_median:
    delta_u_px: 1.28
    delta_v_px: 0.49
    delta_z: -0.00108
    lateral_px: 2.15
  duration_median_s: 1.8
  prototype:
    speed_mean: 0.0637
    speed_peak: 0.0285
    speed_var: 0.0147
    acc_mean: 0.691
    acc_peak: 0.3938
    tip_visible_frac: 0.0
    sdef_mean: -0.0038
    sdef_peak: -0.0789
    sdef_var: -0.027
    sdef_energy: -0.0018
    duration: 0.0754
    delta_u: 0.0101
    delta_v: 0.0258
    delta_z: -0.0324
- id: 10
  cluster: C11
  size: 12
  name: local_workspace_shift#3
  base_name: local_workspace_shift
  dominant_type: depth
  type_share:
    depth: 0.833
    interaction: 0.167
  direction:
  - 1
  - 0
  - 1
  direction_share:
    1,0,1: 0.75
    1,1,1: 0.083
    0,0,1: 0.083
    0,1,1: 0.083
  action_median:
    delta_u_px: -38.89
    delta_v_px: -3.0
    delta_z: -0.01775
    lateral_px: 46.28
  duration_median_s: 1.83
  prototype:
    speed_mean: 0.2135
    speed_peak: 0.0828
    speed_var: -0.0051
    acc_mean: -0.0311
    acc_peak: 0.0045
    tip_visible_frac: -0.0032
    sdef_mean: 0.0108
    sdef_peak: 0.0218
    sdef_var: 0.0374
    sdef_energy: 0.2516
    depth_dir: -0.5491
    depth_abs_dlogz: 0.0188
    depth_rate_mean: -0.214
    duration: -0.0139
    delta_u: -0.2802
    delta_v: -0.0616
    delta_z: -0.1556
- id: 11
  cluster: C12
  size: 18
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
    delta_u_px: 0.05
    delta_v_px: 0.09
    delta_z: 0.00033
    lateral_px: 0.34
  duration_median_s: 1.365
  prototype:
    speed_mean: -0.4864
    speed_peak: -0.4045
    speed_var: -0.0785
    acc_mean: -0.1711
    acc_peak: -0.1888
    tip_visible_frac: 0.0141
    sdef_mean: -0.163
    sdef_peak: -0.1645
    sdef_var: -0.0681
    sdef_energy: -0.3545
    duration: -0.2125
    delta_u: -0.0023
    delta_v: -0.05
    delta_z: 0.0091
direction_convention: 'camera command: +u view right, +v view down, +z advance; d = -sign(Delta) outside the deadbands'
deadbands:
  du_px: 15.0
  dv_px: 15.0
  dz_m: 0.004
  dz_rel: 0.04
provenance:
  code_version: a0f96e36d8aace03975ed6d4faec154ddd2f6f26+dirty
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
  events: 169
  kb_hash: a23dc7cdbb04a0e7
