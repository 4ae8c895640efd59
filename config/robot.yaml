# Robot, scope and trocar: shared by the simulator and the controller, so that
# swapping the sim for the real arm is a change of parameters, not of code.
/**:
  ros__parameters:
    urdf_path: lapcam_nodes/description/urdf/er7pro_scope.urdf       # relative to the repository root, or absolute
    joint_names: [joint1, joint2, joint3, joint4, joint5, joint6, joint7]
    scope_base_frame: scope_base                # p_i (proximal end of the shaft)
    scope_tip_frame: scope_tip                  # p_{i+1} (distal end)
    camera_frame: camera_optical                # z out of the lens, x right, y down
    scope_length: 0.38                          # m, p_i to p_{i+1}
    trocar_xyz: [0.65, 0.0, 0.15]               # m, world (robot base) frame
    lambda_initial: 0.55                        # penetration ratio at the home pose
    # Home pose: scope through the trocar at lambda_initial, tilted 22 deg from vertical.
    initial_joint_positions: [0.3956, 0.025, -0.4075, 1.4098, 0.014, 1.3283, 0.0]
