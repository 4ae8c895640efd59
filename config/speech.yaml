# speech_override (lapcam_nodes/speech_override.py). The command table is in the README.
/**:
  ros__parameters:
    direction_ttl_s: 2.0       # a voice direction is executed this long, then expires
    max_len: 80                # longer text is rejected
