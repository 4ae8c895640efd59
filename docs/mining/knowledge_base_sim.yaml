format: lapcam-strategy-kb/1
n_clusters: 12
strategies:
- id: 0
  cluster: C1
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
    delta_u_px: 1.22
    delta_v_px: -0.05
    delta_z: 0.01204
    lateral_px: 3.59
  duration_median_s: 4.14
  prototype:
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
    duration: 0.3536
    delta_u: 0.0208
    delta_v: 0.0142
    delta_z: 0.1208
- id: 1
  cluster: C2
  size: 11
  name: vertical_tracking
  base_name: vertical_tracking
  dominant_type: interaction
  type_share:
    interaction: 0.636
    depth: 0.364
  direction:
  - 0
  - -1
  - 0
  direction_share:
    0,-1,0: 0.364
    0,0,0: 0.273
    -1,-1,-1: 0.182
    0,-1,-1: 0.091
    0,0,-1: 0.091
  action_median:
    delta_u_px: 0.06
    delta_v_px: 37.62
    delta_z: 0.0004
    lateral_px: 37.64
  duration_median_s: 1.73
  prototype:
    speed_mean: 0.095
    speed_peak: -0.0294
    speed_var: 0.0122
    acc_mean: -0.0061
    acc_peak: -0.0885
    tip_visible_frac: 0.0
    sdef_mean: -0.2622
    sdef_peak: -0.0953
    sdef_var: -0.0169
    sdef_energy: -0.1487
    depth_dir: 0.0365
    depth_abs_dlogz: -0.161
    depth_rate_mean: 0.0352
    duration: 0.0475
    delta_u: -0.0038
    delta_v: 0.7492
    delta_z: 0.0011
- id: 2
  cluster: C3
  size: 28
  name: depth_approach
  base_name: depth_approach
  dominant_type: depth
  type_share:
    depth: 0.964
    interaction: 0.036
  direction:
  - 0
  - 0
  - 1
  direction_share:
    0,0,1: 0.679
    -1,0,1: 0.107
    -1,1,1: 0.071
    -1,-1,1: 0.071
    0,-1,1: 0.036
  action_median:
    delta_u_px: 6.65
    delta_v_px: 1.38
    delta_z: -0.02236
    lateral_px: 9.06
  duration_median_s: 2.235
  prototype:
    speed_mean: -0.0543
    speed_peak: -0.0012
    speed_var: -0.0025
    acc_mean: -0.0423
    acc_peak: -0.0314
    tip_visible_frac: 0.0
    sdef_mean: -0.0785
    sdef_peak: -0.187
    sdef_var: -0.1356
    sdef_energy: 0.0274
    depth_dir: -0.7703
    depth_abs_dlogz: 0.0579
    depth_rate_mean: -0.3082
    duration: 0.0671
    delta_u: 0.0745
    delta_v: 0.0104
    delta_z: -0.2586
- id: 3
  cluster: C4
  size: 18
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
    0,0,0: 0.889
    0,0,1: 0.111
  action_median:
    delta_u_px: 0.06
    delta_v_px: 0.09
    delta_z: 4.0e-05
    lateral_px: 0.38
  duration_median_s: 1.3
  prototype:
    speed_mean: -0.4968
    speed_peak: -0.4141
    speed_var: -0.0785
    acc_mean: -0.1796
    acc_peak: -0.2203
    tip_visible_frac: 0.0198
    sdef_mean: -0.2716
    sdef_peak: -0.1645
    sdef_var: -0.0833
    sdef_energy: -0.3946
    duration: -0.231
    delta_u: -0.011
    delta_v: -0.0561
    delta_z: -0.0083
- id: 4
  cluster: C5
  size: 9
  name: vertical_tracking#2
  base_name: vertical_tracking
  dominant_type: interaction
  type_share:
    interaction: 0.778
    depth: 0.222
  direction:
  - 0
  - 1
  - 0
  direction_share:
    0,1,0: 0.444
    0,1,1: 0.222
    0,0,-1: 0.111
    1,1,1: 0.111
    0,0,1: 0.111
  action_median:
    delta_u_px: 0.9
    delta_v_px: -33.41
    delta_z: -0.00184
    lateral_px: 33.43
  duration_median_s: 1.47
  prototype:
    speed_mean: 0.2575
    speed_peak: 0.0614
    speed_var: 0.0182
    acc_mean: 0.0344
    acc_peak: -0.007
    tip_visible_frac: 0.0
    sdef_mean: 0.0293
    sdef_peak: 0.2351
    sdef_var: 0.0818
    sdef_energy: -0.1019
    depth_dir: -0.4156
    depth_abs_dlogz: 0.0559
    depth_rate_mean: -0.1442
    duration: -0.0453
    delta_u: -0.011
    delta_v: -0.4519
    delta_z: -0.0376
- id: 5
  cluster: C6
  size: 21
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
    0,0,0: 0.619
    0,0,1: 0.19
    -1,0,1: 0.048
    1,0,1: 0.048
    -1,0,-1: 0.048
  action_median:
    delta_u_px: 0.81
    delta_v_px: 0.28
    delta_z: -0.00064
    lateral_px: 1.71
  duration_median_s: 2.0
  prototype:
    speed_mean: 0.2081
    speed_peak: 0.117
    speed_var: 0.0538
    acc_mean: 0.6531
    acc_peak: 0.4238
    tip_visible_frac: 0.0034
    sdef_mean: 0.0077
    sdef_peak: -0.0484
    sdef_var: -0.0274
    sdef_energy: 0.0255
    duration: 0.0458
    delta_u: -0.0007
    delta_v: 0.0
    delta_z: -0.0245
- id: 6
  cluster: C7
  size: 5
  name: local_workspace_shift
  base_name: local_workspace_shift
  dominant_type: depth
  type_share:
    depth: 1.0
  direction:
  - 1
  - -1
  - -1
  direction_share:
    1,-1,-1: 0.4
    0,-1,-1: 0.2
    1,0,-1: 0.2
    0,0,-1: 0.2
  action_median:
    delta_u_px: -16.45
    delta_v_px: 21.4
    delta_z: 0.04919
    lateral_px: 21.7
  duration_median_s: 3.26
  prototype:
    speed_mean: -0.2887
    speed_peak: -0.1742
    speed_var: -0.0256
    acc_mean: -0.1283
    acc_peak: -0.1276
    tip_visible_frac: 0.0
    depth_dir: 0.0236
    depth_abs_dlogz: 0.3604
    depth_rate_mean: 0.1599
    duration: 0.2989
    delta_u: -0.1343
    delta_v: 0.2537
    delta_z: 0.5632
- id: 7
  cluster: C8
  size: 14
  name: depth_withdrawal
  base_name: depth_withdrawal
  dominant_type: depth
  type_share:
    depth: 0.857
    interaction: 0.143
  direction:
  - 0
  - 0
  - -1
  direction_share:
    0,0,-1: 0.571
    0,1,-1: 0.214
    1,1,-1: 0.143
    1,0,-1: 0.071
  action_median:
    delta_u_px: -7.03
    delta_v_px: -5.89
    delta_z: 0.02842
    lateral_px: 11.54
  duration_median_s: 2.3
  prototype:
    speed_mean: -0.005
    speed_peak: 0.133
    speed_var: 0.0244
    acc_mean: -0.0671
    acc_peak: -0.0522
    tip_visible_frac: -0.0359
    sdef_mean: 0.1028
    sdef_peak: 0.0274
    sdef_var: -0.0073
    sdef_energy: 0.057
    depth_dir: 0.0365
    depth_abs_dlogz: 0.1669
    depth_rate_mean: 0.2376
    duration: 0.062
    delta_u: -0.1149
    delta_v: -0.1886
    delta_z: 0.449
- id: 8
  cluster: C9
  size: 21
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
    0,0,0: 0.952
    0,0,1: 0.048
  action_median:
    delta_u_px: 0.01
    delta_v_px: -0.02
    delta_z: 0.0003
    lateral_px: 0.37
  duration_median_s: 1.74
  prototype:
    speed_mean: -0.0316
    speed_peak: -0.0103
    speed_var: 0.0041
    acc_mean: 0.0605
    acc_peak: 0.0477
    tip_visible_frac: 0.0
    sdef_mean: 0.4775
    sdef_peak: 0.4694
    sdef_var: 0.457
    sdef_energy: 0.3272
    duration: -0.0012
    delta_u: -0.0026
    delta_v: -0.0052
    delta_z: 0.0001
- id: 9
  cluster: C10
  size: 13
  name: depth_withdrawal#2
  base_name: depth_withdrawal
  dominant_type: depth
  type_share:
    depth: 0.692
    contamination: 0.308
  direction:
  - 0
  - 0
  - -1
  direction_share:
    0,0,-1: 0.615
    1,-1,-1: 0.154
    0,1,-1: 0.077
    1,0,-1: 0.077
    1,1,-1: 0.077
  action_median:
    delta_u_px: -4.51
    delta_v_px: 1.43
    delta_z: 0.01431
    lateral_px: 9.72
  duration_median_s: 1.2
  prototype:
    speed_mean: -0.1163
    speed_peak: -0.0403
    speed_var: -0.0008
    acc_mean: 0.0698
    acc_peak: 0.1479
    tip_visible_frac: -0.0157
    depth_dir: 0.0175
    depth_abs_dlogz: -0.0452
    depth_rate_mean: 0.1126
    f_q10: -0.1128
    f_q50: -0.1128
    f_q90: 0.2233
    c_q10: -0.2156
    c_q50: -0.1994
    c_q90: 0.2333
    v_min: -0.1571
    scont_q50: -0.0298
    scont_q90: 0.1765
    scont_max: 0.1728
    duration: -0.038
    delta_u: -0.0441
    delta_v: -0.0013
    delta_z: 0.1451
- id: 10
  cluster: C11
  size: 11
  name: global_workspace_transition
  base_name: global_workspace_transition
  dominant_type: depth
  type_share:
    depth: 0.636
    interaction: 0.364
  direction:
  - -1
  - 0
  - -1
  direction_share:
    -1,0,-1: 0.545
    -1,0,0: 0.182
    0,0,-1: 0.091
    -1,0,1: 0.091
    -1,1,-1: 0.091
  action_median:
    delta_u_px: 31.31
    delta_v_px: 1.86
    delta_z: 0.0071
    lateral_px: 31.33
  duration_median_s: 1.0
  prototype:
    speed_mean: 0.421
    speed_peak: 0.1577
    speed_var: 0.0307
    acc_mean: 0.0749
    acc_peak: 0.0186
    tip_visible_frac: 0.0
    sdef_mean: 0.2065
    sdef_peak: 0.1474
    sdef_var: 0.1474
    sdef_energy: -0.0039
    depth_dir: 0.0311
    depth_abs_dlogz: -0.1074
    depth_rate_mean: 0.1979
    duration: -0.177
    delta_u: 0.5201
    delta_v: 0.0772
    delta_z: 0.1409
- id: 11
  cluster: C12
  size: 9
  name: local_workspace_shift#2
  base_name: local_workspace_shift
  dominant_type: depth
  type_share:
    depth: 0.667
    interaction: 0.333
  direction:
  - 1
  - 0
  - 1
  direction_share:
    1,0,1: 0.778
    1,0,0: 0.222
  action_median:
    delta_u_px: -51.83
    delta_v_px: -1.42
    delta_z: -0.01108
    lateral_px: 52.5
  duration_median_s: 1.14
  prototype:
    speed_mean: 0.2728
    speed_peak: 0.0683
    speed_var: -0.0036
    acc_mean: -0.0045
    acc_peak: -0.0451
    tip_visible_frac: 0.0
    sdef_mean: -0.283
    sdef_peak: -0.1875
    sdef_var: -0.0761
    sdef_energy: -0.2824
    depth_dir: -0.598
    depth_abs_dlogz: -0.0095
    depth_rate_mean: -0.2527
    duration: -0.0903
    delta_u: -0.4969
    delta_v: -0.0434
    delta_z: -0.1317
direction_convention: 'camera command: +u view right, +v view down, +z advance; d = -sign(Delta) outside the deadbands'
deadbands:
  du_px: 15.0
  dv_px: 15.0
  dz_m: 0.004
  dz_rel: 0.04
provenance:
  code_version: ef1ade11ff4e4a6951c0ef517d7e3bf4d7fca448+dirty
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
        kin: 1.0
        bio: 1.0
        nav: 1.0
        vis: 1.0
        time: 1.0
        act: 10.0
      type_weight: 2.0
      action_encoding: normalised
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
      neg_ratio: 1.0
      embed_knn: 20
      embed_mix: 0.5
      w_edge: 1.0
      w_agree: 1.0
      w_zero: 1.0
      nmf_iters: 300
      nmf_tol: 1.0e-05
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
  kb_hash: a5ddf15c7c523044
