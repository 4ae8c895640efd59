format: lapcam-strategy-kb/1
n_clusters: 12
strategies:
- id: 0
  cluster: C1
  size: 24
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
    0,0,1: 1.0
  action_median:
    delta_u_px: 5.41
    delta_v_px: 2.3
    delta_z: -0.02111
    lateral_px: 8.47
  duration_median_s: 1.8
  prototype:
    speed_mean: -0.0784
    speed_peak: 0.0007
    speed_var: -0.0014
    acc_mean: -0.0308
    acc_peak: 0.0125
    tip_visible_frac: 0.0
    depth_dir: -0.5796
    depth_abs_dlogz: 0.0158
    depth_rate_mean: -0.3049
    duration: 0.0869
    delta_u: 0.0543
    delta_v: 0.0409
    delta_z: -0.371
- id: 1
  cluster: C2
  size: 23
  name: depth_withdrawal
  base_name: depth_withdrawal
  dominant_type: depth
  type_share:
    depth: 0.957
    contamination: 0.043
  direction:
  - 0
  - 0
  - -1
  direction_share:
    0,0,-1: 0.696
    1,0,0: 0.174
    1,-1,-1: 0.087
    0,1,-1: 0.043
  action_median:
    delta_u_px: -13.89
    delta_v_px: -0.92
    delta_z: 0.01572
    lateral_px: 19.4
  duration_median_s: 1.47
  prototype:
    speed_mean: -0.0001
    speed_peak: 0.1079
    speed_var: 0.019
    acc_mean: -0.0746
    acc_peak: -0.0464
    tip_visible_frac: 0.0
    depth_dir: 0.321
    depth_abs_dlogz: -0.0583
    depth_rate_mean: 0.2433
    f_q10: -0.1598
    f_q50: -0.1935
    f_q90: 0.2888
    c_q10: -0.2818
    c_q50: -0.2738
    c_q90: 0.3125
    v_min: -0.1978
    scont_q50: 0.0
    scont_q90: 0.1179
    scont_max: 0.4068
    duration: 0.0437
    delta_u: -0.1108
    delta_v: -0.1228
    delta_z: 0.203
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
    speed_mean: -0.0897
    speed_peak: -0.0813
    speed_var: -0.0344
    acc_mean: -0.0706
    acc_peak: -0.0839
    tip_visible_frac: 0.0
    sdef_mean: -0.153
    sdef_peak: -0.0406
    sdef_var: -0.0112
    sdef_energy: -0.1878
    duration: -0.02
    delta_u: 0.003
    delta_v: 0.0501
    delta_z: -0.2629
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
  duration_median_s: 1.135
  prototype:
    speed_mean: -0.5142
    speed_peak: -0.428
    speed_var: -0.1079
    acc_mean: -0.1922
    acc_peak: -0.1882
    tip_visible_frac: 0.0003
    sdef_mean: -0.2163
    sdef_peak: -0.1198
    sdef_var: -0.043
    sdef_energy: -0.3858
    duration: -0.1964
    delta_u: -0.029
    delta_v: -0.0494
    delta_z: 0.0136
- id: 4
  cluster: C5
  size: 17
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
    0,0,0: 0.647
    0,0,-1: 0.176
    0,0,1: 0.176
  action_median:
    delta_u_px: 0.56
    delta_v_px: 0.14
    delta_z: -0.00072
    lateral_px: 1.31
  duration_median_s: 1.8
  prototype:
    speed_mean: -0.0792
    speed_peak: -0.0196
    speed_var: -0.0124
    acc_mean: 0.1188
    acc_peak: 0.2505
    tip_visible_frac: -0.0451
    sdef_mean: -0.0596
    sdef_peak: -0.0352
    sdef_var: -0.0144
    sdef_energy: -0.0594
    duration: 0.0648
    delta_u: 0.0071
    delta_v: 0.0092
    delta_z: -0.0137
- id: 5
  cluster: C6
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
    -1,0,-1: 0.1
    0,0,0: 0.1
  action_median:
    delta_u_px: 1.31
    delta_v_px: -0.98
    delta_z: 0.01091
    lateral_px: 4.02
  duration_median_s: 4.07
  prototype:
    speed_mean: 0.1643
    speed_peak: 0.2496
    speed_var: 0.0345
    acc_mean: 0.2146
    acc_peak: 0.0702
    tip_visible_frac: 0.0005
    sdef_mean: -0.4736
    sdef_peak: -0.1608
    sdef_var: -0.0542
    sdef_energy: -0.578
    f_q10: 0.3348
    f_q50: 0.2679
    f_q90: -0.1472
    c_q10: 0.0454
    c_q50: 0.0779
    c_q90: -0.0701
    v_min: 0.2862
    scont_q50: 0.0
    scont_q90: 0.0
    scont_max: -0.0429
    duration: 0.4712
    delta_u: 0.0058
    delta_v: -0.0064
    delta_z: 0.1408
- id: 6
  cluster: C7
  size: 4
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
    -1,1,1: 0.5
    0,0,1: 0.5
  action_median:
    delta_u_px: 48.34
    delta_v_px: -25.38
    delta_z: -0.0691
    lateral_px: 57.07
  duration_median_s: 2.495
  prototype:
    speed_mean: -0.0406
    speed_peak: -0.0229
    speed_var: -0.006
    acc_mean: -0.0634
    acc_peak: -0.0529
    tip_visible_frac: -0.2753
    depth_dir: -0.2626
    depth_abs_dlogz: 0.4345
    depth_rate_mean: -0.3141
    duration: 0.1179
    delta_u: 0.2641
    delta_v: -0.2632
    delta_z: -0.5158
- id: 7
  cluster: C8
  size: 14
  name: horizontal_tracking
  base_name: horizontal_tracking
  dominant_type: interaction
  type_share:
    interaction: 0.5
    depth: 0.5
  direction:
  - -1
  - 0
  - 0
  direction_share:
    -1,0,0: 0.214
    0,0,0: 0.214
    -1,0,1: 0.143
    -1,0,-1: 0.143
    0,-1,-1: 0.071
  action_median:
    delta_u_px: 40.56
    delta_v_px: 1.22
    delta_z: 0.00709
    lateral_px: 45.92
  duration_median_s: 1.635
  prototype:
    speed_mean: 0.2068
    speed_peak: 0.1757
    speed_var: 0.0455
    acc_mean: 0.0188
    acc_peak: 0.0361
    tip_visible_frac: 0.0001
    sdef_mean: 0.238
    sdef_peak: 0.341
    sdef_var: 0.1888
    sdef_energy: 0.2585
    depth_dir: 0.3108
    depth_abs_dlogz: -0.1094
    depth_rate_mean: 0.1904
    duration: 0.0099
    delta_u: 0.2447
    delta_v: 0.0204
    delta_z: 0.0616
- id: 8
  cluster: C9
  size: 10
  name: depth_withdrawal#2
  base_name: depth_withdrawal
  dominant_type: depth
  type_share:
    depth: 0.9
    interaction: 0.1
  direction:
  - 0
  - 0
  - -1
  direction_share:
    0,0,-1: 0.9
    -1,0,-1: 0.1
  action_median:
    delta_u_px: 0.21
    delta_v_px: -2.02
    delta_z: 0.0165
    lateral_px: 5.26
  duration_median_s: 1.405
  prototype:
    speed_mean: -0.0198
    speed_peak: 0.0076
    speed_var: 0.0094
    acc_mean: 0.0686
    acc_peak: 0.134
    tip_visible_frac: -0.1513
    sdef_mean: -0.1264
    sdef_peak: -0.0551
    sdef_var: 0.019
    sdef_energy: -0.1103
    depth_dir: 0.3897
    depth_abs_dlogz: -0.0408
    depth_rate_mean: 0.2767
    duration: -0.0332
    delta_u: 0.006
    delta_v: 0.0058
    delta_z: 0.2399
- id: 9
  cluster: C10
  size: 33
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
    0,0,0: 0.97
    0,1,0: 0.03
  action_median:
    delta_u_px: 0.07
    delta_v_px: -0.05
    delta_z: 0.00016
    lateral_px: 0.38
  duration_median_s: 1.34
  prototype:
    speed_mean: 0.1546
    speed_peak: 0.1494
    speed_var: 0.0312
    acc_mean: 0.0921
    acc_peak: 0.1196
    tip_visible_frac: 0.0002
    sdef_mean: 0.3385
    sdef_peak: 0.316
    sdef_var: 0.1729
    sdef_energy: 0.2825
    duration: -0.011
    delta_u: -0.0034
    delta_v: -0.0311
    delta_z: -0.0
- id: 10
  cluster: C11
  size: 5
  name: contamination_withdrawal
  base_name: contamination_withdrawal
  dominant_type: contamination
  type_share:
    contamination: 0.6
    depth: 0.4
  direction:
  - 1
  - 0
  - -1
  direction_share:
    1,-1,-1: 0.4
    1,0,1: 0.4
    0,0,-1: 0.2
  action_median:
    delta_u_px: -42.34
    delta_v_px: 4.61
    delta_z: 0.04332
    lateral_px: 52.82
  duration_median_s: 9.6
  prototype:
    speed_mean: 0.1773
    speed_peak: 0.2448
    speed_var: 0.2698
    acc_mean: 0.0318
    acc_peak: 0.2109
    tip_visible_frac: -0.0192
    depth_dir: -0.3849
    depth_abs_dlogz: 0.1004
    depth_rate_mean: -0.1702
    f_q10: -0.0892
    f_q50: -0.1049
    f_q90: 0.2181
    c_q10: -0.1979
    c_q50: -0.1882
    c_q90: 0.2144
    v_min: -0.1373
    scont_q50: 0.0
    scont_q90: 0.3265
    scont_max: 0.3265
    duration: 0.633
    delta_u: -0.1963
    delta_v: 0.0598
    delta_z: 0.2366
- id: 11
  cluster: C12
  size: 13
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
    0,0,0: 0.923
    1,0,0: 0.077
  action_median:
    delta_u_px: -6.04
    delta_v_px: 18.52
    delta_z: -0.00105
    lateral_px: 26.78
  duration_median_s: 1.34
  prototype:
    speed_mean: 0.1823
    speed_peak: 0.0323
    speed_var: 0.0351
    acc_mean: 0.1156
    acc_peak: 0.0
    tip_visible_frac: 0.1482
    sdef_mean: -0.0848
    sdef_peak: -0.036
    sdef_var: -0.0549
    sdef_energy: -0.07
    duration: -0.0187
    delta_u: -0.0844
    delta_v: 0.4731
    delta_z: -0.0177
direction_convention: 'camera command: +u view right, +v view down, +z advance; d = -sign(Delta) outside the deadbands'
deadbands:
  du_px: 15.0
  dv_px: 15.0
  dz_m: 0.004
  dz_rel: 0.04
provenance:
  code_version: 1337436562c882944ab8094faeb832041129d71e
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
  kb_hash: ed860fa8774e7d91
