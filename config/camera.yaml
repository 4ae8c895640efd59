# Scope camera model. The simulator renders with exactly this pinhole model and
# camera_stream publishes it as sensor_msgs/CameraInfo.
/**:
  ros__parameters:
    width: 640
    height: 480
    vertical_fov_deg: 60.0        # fy = (height/2) / tan(vfov/2); square pixels, centred principal point
    near_clip: 0.002              # m (renderer)
    far_clip: 0.6                 # m (renderer)
    frame_id: camera_optical
