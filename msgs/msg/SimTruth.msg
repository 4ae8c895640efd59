# Simulator ground truth, for evaluation only: no control or mining code reads it.
std_msgs/Header header
geometry_msgs/Point tool_tip        # world, m
bool tip_in_view
float64 tip_u
float64 tip_v
float64 tip_depth                   # m along the optical axis
geometry_msgs/Point rcm_point       # point of the shaft at the trocar, world
geometry_msgs/Point trocar
float64 rcm_error_mm
float64 lambda_ratio
geometry_msgs/Pose camera_pose      # camera_optical in world
bool second_present                 # a second instrument is in the scene (and inside the body)
bool second_tip_in_view
float64 second_tip_u
float64 second_tip_v
