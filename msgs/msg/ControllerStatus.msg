# State of the IBVS-RCM controller, published every cycle.
uint8 MODE_HOLD=0
uint8 MODE_TRACKING=1
uint8 MODE_ESTOP=2
uint8 MODE_CLEANING=3
uint8 MODE_FAULT=4

std_msgs/Header header
uint8 mode
string reason              # why it holds; empty while tracking
string active_source       # baseline, predictor, voice, cleaning, none
float64[2] feature         # f (px)
float64[2] feature_desired # f_d (px)
float64 lambda_ratio       # penetration ratio lambda
float64 lambda_desired
float64 rcm_error_mm
float64 tip_speed          # m/s after the filter
float64 compute_ms         # Jacobians + law + QP this cycle
bool qp_ok
float64 qp_max_violation   # the filter's own check of its solution
float64[] joint_velocity_cmd
