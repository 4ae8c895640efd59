"""Braking a joint velocity to rest within an acceleration bound, on the pivot.

Why scaling: a velocity that satisfied the RCM equality (J_rcm x = 0 to first order) still
satisfies it when multiplied by s in [0, 1]; clipping each joint toward zero on its own
changes the direction of the motion, and the shaft then drags at the trocar. One step of ``brake_step``
takes the largest scale-down that no joint's velocity change exceeds ``a_dt`` for.
"""
from __future__ import annotations

import numpy as np


def brake_scale(v: np.ndarray, a_dt) -> float:
    """s in [0, 1) such that |v_j - s v_j| <= a_dt_j for every joint, as small as allowed."""
    speed = np.abs(np.asarray(v, dtype=float))
    moving = speed > 0
    if not moving.any():
        return 0.0
    a = np.broadcast_to(np.asarray(a_dt, dtype=float), speed.shape)
    return max(0.0, 1.0 - float(np.min(a[moving] / speed[moving])))


def brake_step(v: np.ndarray, a_dt) -> np.ndarray:
    """The next command of a stop from ``v``: ``v`` scaled by ``brake_scale`` (zero once reachable)."""
    v = np.asarray(v, dtype=float)
    return brake_scale(v, a_dt) * v
