"""A model of a human camera assistant, the manual arm of the closed-loop comparison.

The assistant knows what a human at the table knows (where the instruments are, the task
at hand, smoke, a dirty lens): its decisions are the simulator's expert operator
(sim/expert.py ExpertOperator, the paper's strategies) seen through human limits:

* reaction delay 0.3-0.8 s (perception to action; drawn per procedure, grows with fatigue);
* overshoot: a motion is carried on past its goal more often and longer than the expert
  does (the stop decision is late by the reaction delay, McRuer's crossover model);
* physiological tremor, 8-12 Hz, as an angular oscillation of the scope about the trocar
  (the hand moves the handle, the trocar is the pivot), band-limited noise from a sum of
  sinusoids, amplitude growing with fatigue;
* fatigue over a long run: tremor amplitude and delay grow linearly with time, and a slow
  postural drift (0.1-0.5 Hz) adds to the pose.
Parameter values and their sources: docs/predictor.md ("The human camera-assistant model").

The tremor is a joint velocity that keeps the remote centre of motion: the camera's
angular velocity about its x and y axes is prescribed and the shaft point at the trocar
must not move (least-squares through pinv([J_cam,omega; J_rcm])).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np


@dataclass
class AssistantParams:
    delay_s: tuple[float, float] = (0.3, 0.8)       # reaction delay range (drawn per procedure)
    tremor_hz: tuple[float, float] = (8.0, 12.0)    # physiological tremor band
    tremor_mrad_rms: float = 1.2                    # angular tremor of the scope at the start (rms, per axis)
    drift_hz: tuple[float, float] = (0.1, 0.5)      # postural sway band
    drift_mrad_rms: float = 2.0                     # angular sway at the start (rms, per axis)
    fatigue_per_min: float = 0.10                   # +10 % tremor / sway amplitude per minute held
    delay_fatigue_per_min: float = 0.03             # +3 % reaction delay per minute
    overshoot_prob: float = 0.5                     # share of motions carried past the goal
    overshoot_s: tuple[float, float] = (0.3, 0.6)
    n_sines: int = 12                               # components of the band-limited noise
    seed: int = 0

    def to_dict(self) -> dict:
        return asdict(self)


class BandNoise:
    """Zero-mean band-limited noise with unit rms: sum of sinusoids, random frequencies in the
    band and random phases (deterministic per seed); its derivative is analytic."""

    def __init__(self, band: tuple[float, float], n: int, rng: np.random.Generator, dims: int = 2) -> None:
        self.f = rng.uniform(band[0], band[1], (dims, n))
        self.phi = rng.uniform(0, 2 * math.pi, (dims, n))
        self.a = math.sqrt(2.0 / n)

    def value(self, t: float) -> np.ndarray:
        return self.a * np.sin(2 * math.pi * self.f * t + self.phi).sum(1)

    def rate(self, t: float) -> np.ndarray:
        return self.a * (2 * math.pi * self.f * np.cos(2 * math.pi * self.f * t + self.phi)).sum(1)


class HumanAssistant:
    """Decisions (ExpertOperator with human delay / overshoot) + hand motion (tremor, drift)."""

    def __init__(self, expert_params, p: AssistantParams, width: int, height: int, scope_length: float,
                 lateral_speed_px: float, lambda_max: float) -> None:
        from sim.expert import ExpertOperator

        rng = np.random.default_rng([int(p.seed), 4242])
        self.p = p
        self.delay0 = float(rng.uniform(*p.delay_s))
        ep = expert_params
        ep.latency_s = self.delay0
        ep.overshoot_prob = p.overshoot_prob
        ep.overshoot_s = float(rng.uniform(*p.overshoot_s))
        self.ep = ep
        self.op = ExpertOperator(ep, width, height, scope_length, lateral_speed_px=lateral_speed_px,
                                 lambda_max=lambda_max)
        self.tremor = BandNoise(p.tremor_hz, p.n_sines, rng)
        self.drift = BandNoise(p.drift_hz, p.n_sines, rng)

    def fatigue(self, t: float) -> float:
        return 1.0 + self.p.fatigue_per_min * t / 60.0

    def update(self, t: float, ob, lam: float):
        self.op.p.latency_s = self.delay0 * (1.0 + self.p.delay_fatigue_per_min * t / 60.0)
        return self.op.update(t, ob, lam)

    @property
    def request_clean(self) -> bool:
        return self.op.request_clean

    @request_clean.setter
    def request_clean(self, v: bool) -> None:
        self.op.request_clean = v

    @property
    def mode(self) -> str:
        return self.op.mode

    @property
    def lambda_clean(self) -> float:
        return self.op.lambda_clean

    def hand_omega(self, t: float) -> np.ndarray:
        """Camera angular velocity (rad/s, about camera x and y) of tremor + drift at t."""
        k = self.fatigue(t) * 1e-3
        return k * (self.p.tremor_mrad_rms * self.tremor.rate(t) + self.p.drift_mrad_rms * self.drift.rate(t))

    def hand_qdot(self, t: float, kin, q: np.ndarray, lam: float) -> np.ndarray:
        """Joint velocity of the hand's unsteadiness that keeps the trocar point fixed."""
        kin.update(q)
        J_rcm = kin.J_base + lam * (kin.J_tip - kin.J_base)
        A = np.vstack([kin.J_cam[3:6], J_rcm])
        b = np.zeros(6)
        b[:2] = self.hand_omega(t)
        return np.linalg.pinv(A, rcond=1e-6) @ b
