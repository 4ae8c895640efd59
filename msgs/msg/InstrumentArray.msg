# The identified instruments of one image (at most two), in id order; the header is the image's.
std_msgs/Header header
Instrument[] instruments
