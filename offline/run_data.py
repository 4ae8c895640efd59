"""Arrays of one recorded run, read from its bag: what the metrics and reports need.

Ground truth (/sim/truth) is used here for evaluation only. Each signal is optional:
a bag without it gives an empty series, and the metric that needs it is reported
as unavailable instead of failing.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from lapcam_nodes import topics
from lapcam_nodes.bag import BagReader


@dataclass
class Series:
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cols: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.t)

    def __getitem__(self, k: str) -> np.ndarray:
        return self.cols[k]


def _series(rows: list[dict], t: list[float]) -> Series:
    if not rows:
        return Series()
    return Series(np.asarray(t), {k: np.asarray([r[k] for r in rows]) for k in rows[0]})


@dataclass
class RunData:
    path: Path
    truth: Series          # tip pixel / in view, RCM error, lambda, camera (scope tip) position
    status: Series         # controller: feature, desired feature, lambda, lambda_d, mode
    cleaning: Series       # lens-cleaning supervisor state changes
    image_topic: str | None
    problems: list[str]

    def frames_gray(self, max_side: int | None = None) -> Iterator[np.ndarray]:
        """Grey frames decoded lazily from the bag (a long run does not fit in memory)."""
        import cv2

        from lapcam_nodes.image_codec import image_to_rgb

        if self.image_topic is None:
            return
        with BagReader(self.path) as r:
            for _, _, _, msg in r.decoded(topics=[self.image_topic]):
                try:
                    g = cv2.cvtColor(image_to_rgb(msg), cv2.COLOR_RGB2GRAY)
                except ValueError:
                    continue
                if max_side and max(g.shape) > max_side:
                    s = max_side / max(g.shape)
                    g = cv2.resize(g, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
                yield g


def _stamp(h) -> float:
    return h.stamp.sec + 1e-9 * h.stamp.nanosec


def load_run(path: str | Path, image_topic: str = topics.IMAGE) -> RunData:
    path = Path(path)
    truth, truth_t, status, status_t, clean, clean_t = [], [], [], [], [], []
    with BagReader(path) as r:
        have = r.topics()
        want = [t for t in (topics.SIM_TRUTH, topics.CONTROLLER_STATUS, topics.CLEANING_STATE) if t in have]
        img = image_topic if image_topic in have else next(
            (t for t, ty in have.items() if ty == "sensor_msgs/msg/Image"), None)
        for topic, _, log_ns, m in r.decoded(topics=want):
            if topic == topics.SIM_TRUTH:
                truth_t.append(_stamp(m.header))
                p = m.camera_pose.position
                truth.append(dict(tip_u=m.tip_u, tip_v=m.tip_v, in_view=m.tip_in_view,
                                  rcm_error_mm=m.rcm_error_mm, lam=m.lambda_ratio, tip_depth=m.tip_depth,
                                  cam_x=p.x, cam_y=p.y, cam_z=p.z,
                                  # bags recorded before SimTruth had a second instrument: none
                                  second_present=getattr(m, "second_present", False),
                                  second_in_view=getattr(m, "second_tip_in_view", False)))
            elif topic == topics.CLEANING_STATE:
                clean_t.append(log_ns * 1e-9)
                clean.append(dict(state=m.state, elapsed=m.elapsed))
            else:
                status_t.append(_stamp(m.header))
                status.append(dict(f_u=m.feature[0], f_v=m.feature[1], fd_u=m.feature_desired[0],
                                   fd_v=m.feature_desired[1], lam=m.lambda_ratio, lam_d=m.lambda_desired,
                                   mode=m.mode, qp_ok=m.qp_ok, qp_violation=m.qp_max_violation,
                                   rcm_error_mm=m.rcm_error_mm, compute_ms=m.compute_ms,
                                   tip_speed=m.tip_speed))
        problems = list(r.last_report.problems) if getattr(r, "last_report", None) else []
    return RunData(path, _series(truth, truth_t), _series(status, status_t), _series(clean, clean_t), img,
                   problems)
