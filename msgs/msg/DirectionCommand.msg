# A discrete camera direction in image-based command space (Appendix B).
# du: -1 left, +1 right; dv: -1 up, +1 down; dz: -1 withdraw, +1 advance.
# Each of du, dv, dz, droll is in {-1, 0, +1}; anything else is rejected.
string SOURCE_PREDICTOR=predictor
string SOURCE_VOICE=voice
string SOURCE_BASELINE=baseline
string SOURCE_EXPERT=expert
string SOURCE_TELEOP=teleop

std_msgs/Header header
int8 du
int8 dv
int8 dz
bool has_roll          # optional roll axis (roll levelling)
int8 droll
uint8 strategy_id      # index into the strategy knowledge base; 255 = none
string strategy_name
# Class probabilities per axis, ordered (-1, 0, +1); all zeros when not given.
float32[3] prob_u
float32[3] prob_v
float32[3] prob_z
string source
float32 ttl            # s the command stays valid; 0 = the controller's default
