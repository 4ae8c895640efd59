# One identified instrument (tool_tracker; lapcam_nodes/core/instruments.py), pixel coordinates
# of the rectified image.
string id              # "left" or "right": given at first sight, kept through crossings and short occlusions
bool visible           # matched in this frame (false: its last position, for at most lost_s)
float64 u
float64 v
float32 confidence     # 0..1
float64 entry_u        # where its shaft crosses the field's border; NaN when unknown
float64 entry_v
