# Lens-cleaning supervisor state machine.
uint8 IDLE=0
uint8 RETRACTING=1
uint8 WAITING=2
uint8 REINSERTING=3
uint8 RESTORING=4
uint8 VERIFYING=5
uint8 FAILED=6

std_msgs/Header header
uint8 state
string reason
float32 elapsed        # s since the sequence started
float64 lambda_target  # penetration the controller must servo to while active
float64[] joint_target # while restoring: the stored joint configuration to servo back to (empty otherwise)
