# Instrument tip seen in the image (pixel coordinates of the rectified image).
std_msgs/Header header
bool visible
float64 u
float64 v
float32 confidence     # 0..1
float64 depth          # m along the optical axis; NaN when unknown
string method          # which tracker produced it
