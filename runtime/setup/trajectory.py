"""Desired joint trajectories with continuous jerk (septic blends between postures).

The nominal controller (Sec. IV-B) needs ``q_d, q'_d, q''_d`` and ``q'''_d``. A
septic (7th order) polynomial blend between two postures has zero velocity,
acceleration and jerk at both ends, so a sequence of holds and blends has a
continuous jerk everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from zmpguard.runtime.errors import ScenarioError

__all__ = ["septic_blend", "Segment", "PostureTrajectory"]


def septic_blend(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The septic blend ``h(s) = 35 s^4 - 84 s^5 + 70 s^6 - 20 s^7`` on s in [0, 1]
    and its first three derivatives with respect to s (clipped outside [0, 1]).

    h(0) = 0, h(1) = 1, and h', h'', h''' vanish at both ends.
    """
    s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
    s2, s3 = s * s, s * s * s
    h = s3 * s * (35.0 - 84.0 * s + 70.0 * s2 - 20.0 * s3)
    h1 = 140.0 * s3 * (1.0 - s) ** 3
    h2 = 420.0 * s2 * (1.0 - s) ** 2 * (1.0 - 2.0 * s)
    h3 = 840.0 * s * (1.0 - s) * (1.0 - 5.0 * s + 5.0 * s2)
    return h, h1, h2, h3


@dataclass(frozen=True)
class Segment:
    """A blend from the previous posture to ``posture`` over ``[start, start + duration]`` (s)."""

    start: float
    duration: float
    posture: np.ndarray


class PostureTrajectory:
    """Hold ``initial``, then blend through each segment's posture in turn (rad, s).

    ``sample(t)`` returns the desired sample stacked as ``(q_d, q'_d, q''_d, q'''_d)``
    with shape ``(4n, len(t))``.
    """

    def __init__(self, initial: Sequence[float], segments: Sequence[Segment] = ()) -> None:
        self.initial = np.asarray(initial, dtype=float)
        self.segments = list(segments)
        last = -np.inf
        for k, seg in enumerate(self.segments):
            if seg.duration <= 0:
                raise ScenarioError(f"segment duration must be > 0 s, found {seg.duration}", f"trajectory[{k}].duration")
            if seg.start < last:
                raise ScenarioError(
                    f"segment starts at {seg.start} s, before the previous one ends ({last} s)",
                    f"trajectory[{k}].start",
                )
            if np.shape(seg.posture) != self.initial.shape:
                raise ScenarioError("posture size does not match the robot", f"trajectory[{k}].posture")
            last = seg.start + seg.duration

    @property
    def final(self) -> np.ndarray:
        """The last posture (rad)."""
        return self.segments[-1].posture if self.segments else self.initial

    def sample(self, t: np.ndarray | float) -> np.ndarray:
        """Desired ``(q, q', q'', q''')`` at times ``t`` (s), shape ``(4n, len(t))``."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        n = self.initial.size
        out = np.zeros((4 * n, t.size))
        out[:n] = self.initial[:, None]
        prev = self.initial
        for seg in self.segments:
            s = (t - seg.start) / seg.duration
            h, h1, h2, h3 = septic_blend(s)
            dq = (seg.posture - prev)[:, None]
            active = t >= seg.start
            out[:n] = np.where(active, prev[:, None] + dq * h, out[:n])
            inside = active & (s <= 1.0)
            T = seg.duration
            out[n:2 * n] = np.where(inside, dq * h1 / T, np.where(active, 0.0, out[n:2 * n]))
            out[2 * n:3 * n] = np.where(inside, dq * h2 / T**2, np.where(active, 0.0, out[2 * n:3 * n]))
            out[3 * n:] = np.where(inside, dq * h3 / T**3, np.where(active, 0.0, out[3 * n:]))
            prev = seg.posture
        return out
