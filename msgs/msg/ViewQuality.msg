# View-quality signals (the same functions the offline parser uses).
uint8 LEVEL_CLEAR=0
uint8 LEVEL_MILD=1
uint8 LEVEL_SEVERE=2
uint8 LEVEL_CONTAMINATED=3

std_msgs/Header header
float32 focus          # F(t)
float32 contrast       # C(t)
float32 contamination  # S_cont(t), fraction of the image persistently degraded
uint8 level
string reason
