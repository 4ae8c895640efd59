"""camera_stream: the one entry point for scope images.

Sources: ``topic`` (relay another Image topic, e.g. the simulator's), ``video``
(a file, at its own frame rate, optionally looped) or ``device`` (an OpenCV
camera index). Every frame is validated (encoding, size, buffer length) and
republished on /camera/image_raw with sensor QoS, together with a CameraInfo
built from config/camera.yaml. Frames that fail validation are logged and dropped.

    python -m lapcam_nodes.camera_stream --ros-args --params-file config/camera.yaml \
        -p source:=video -p video_path:=../shared/realdata/cholec_smoke_1000f_256px.mp4 \
        -p width:=256 -p height:=256
"""
from __future__ import annotations

import cv2
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image

from lapcam_nodes import topics
from lapcam_nodes.common import OK, WARN, Health, RateMeter, SENSOR_QOS, declare, declare_params, resolve_path, run
from lapcam_nodes.image_codec import camera_info, rgb_to_image, check_image_msg
from lapcam_nodes.core.camera import CameraModel


class CameraStream(Node):
    def __init__(self):
        super().__init__("camera_stream")
        p = declare(self, source="topic", input_topic=topics.SIM_IMAGE, video_path="",
                    device_index=0, fps=0.0, loop=False, resize=False,
                    image_topic=topics.IMAGE, camera_info_topic=topics.CAMERA_INFO)
        self.p = p
        self.camera = declare_params(self, CameraModel)
        self.size = (self.camera.width, self.camera.height)
        self.image_pub = self.create_publisher(Image, p["image_topic"], SENSOR_QOS)
        self.info_pub = self.create_publisher(CameraInfo, p["camera_info_topic"], SENSOR_QOS)
        self.published = 0
        self.rejected = 0
        self.rate = RateMeter()
        Health(self, lambda: ((OK if self.rate.rate() > 0 else WARN),
                              f"{self.rate.rate():.1f} frames/s ({self.p['source']})",
                              dict(published=self.published, rejected=self.rejected,
                                   rate_hz=f"{self.rate.rate():.1f}")))
        self.cap = None
        if p["source"] == "topic":
            self.create_subscription(Image, p["input_topic"], self.on_image, SENSOR_QOS)
            self.get_logger().info(f"relaying {p['input_topic']} -> {p['image_topic']}")
        elif p["source"] in ("video", "device"):
            target = str(resolve_path(p["video_path"])) if p["source"] == "video" else int(p["device_index"])
            self.cap = cv2.VideoCapture(target)
            if not self.cap.isOpened():
                raise RuntimeError(f"cannot open {p['source']} {target}")
            fps = p["fps"] or self.cap.get(cv2.CAP_PROP_FPS) or 30.0
            self.create_timer(1.0 / fps, self.on_capture)
            self.get_logger().info(f"streaming {p['source']} {target} at {fps:.1f} fps")
        else:
            raise ValueError(f"source must be topic, video or device, not '{p['source']}'")

    def _publish(self, msg: Image):
        info = camera_info(self.camera.K, *self.size, msg.header.stamp, self.camera.frame_id)
        msg.header.frame_id = self.camera.frame_id
        self.image_pub.publish(msg)
        self.info_pub.publish(info)
        self.published += 1
        self.rate.tick()

    def on_image(self, msg: Image):
        try:
            check_image_msg(msg, self.size)
        except ValueError as e:
            self.rejected += 1
            self.get_logger().warning(f"frame rejected: {e}", throttle_duration_sec=1.0)
            return
        self._publish(msg)

    def on_capture(self):
        ok, bgr = self.cap.read()
        if not ok and self.p["loop"] and self.p["source"] == "video":
            self.cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok, bgr = self.cap.read()
        if not ok:
            self.get_logger().info(f"end of {self.p['source']} after {self.published} frames", once=True)
            return
        if (bgr.shape[1], bgr.shape[0]) != self.size:
            if not self.p["resize"]:
                self.rejected += 1
                self.get_logger().warning(f"frame rejected: {bgr.shape[1]}x{bgr.shape[0]}, camera config says "
                                          f"{self.size[0]}x{self.size[1]} (set resize:=true or width/height)",
                                          throttle_duration_sec=1.0)
                return
            bgr = cv2.resize(bgr, self.size, interpolation=cv2.INTER_AREA)
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        self._publish(rgb_to_image(rgb, self.get_clock().now().to_msg(), self.camera.frame_id))

    def close(self):
        if self.cap is not None:
            self.cap.release()


def main(args=None):
    return run(CameraStream, args)


if __name__ == "__main__":
    main()
