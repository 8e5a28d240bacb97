"""SET_POSITION_TARGET_LOCAL_NED -> a NED reference, following PX4's receiver (PROTOCOL.md 1.1-1.3).

Pure: every ignore bit turns its field into NaN, non-finite values count as ignored, FORCE is
rejected, frames other than LOCAL_NED (1) and BODY_NED (8) are rejected, and at least one of
position/velocity/acceleration must survive. BODY_NED rotates velocity and acceleration by the
current heading; its position is ignored (as in PX4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

FRAME_LOCAL_NED = 1
FRAME_BODY_NED = 8
MASK_POS = 0b111
MASK_VEL = 0b111 << 3
MASK_ACC = 0b111 << 6
MASK_FORCE = 1 << 9
MASK_YAW = 1 << 10
MASK_YAW_RATE = 1 << 11
HUGE = 1e15
"""Finite but absurd values (e.g. 3e38 from a fuzzer) are treated like NaN: ignored."""


@dataclass(frozen=True)
class Reference:
    """A decoded setpoint in the vehicle's LOCAL_NED frame (NaN = not controlled)."""

    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    yaw: float
    yaw_rate: float

    @property
    def kind(self) -> str:
        """'position', 'velocity' or 'acceleration': the highest-order field set."""
        if np.isfinite(self.pos).any():
            return "position"
        if np.isfinite(self.vel).any():
            return "velocity"
        return "acceleration"


class SetpointError(ValueError):
    """A setpoint PX4 would drop, with the STATUSTEXT it would print."""


def _field(values: tuple[float, float, float], ignored: bool) -> np.ndarray:
    if ignored:
        return np.full(3, np.nan)
    arr = np.array(values, dtype=float)
    arr[~np.isfinite(arr) | (np.abs(arr) > HUGE)] = np.nan
    return arr


def _scalar(value: float, ignored: bool) -> float:
    if ignored or not math.isfinite(value) or abs(value) > HUGE:
        return math.nan
    return float(value)


def decode_local_ned(type_mask: int, frame: int, pos: tuple[float, float, float],
                     vel: tuple[float, float, float], acc: tuple[float, float, float],
                     yaw: float, yaw_rate: float, heading_rad: float) -> Reference:
    """Decode the fields of one SET_POSITION_TARGET_LOCAL_NED; raises SetpointError."""
    if frame not in (FRAME_LOCAL_NED, FRAME_BODY_NED):
        raise SetpointError(f"coordinate frame {frame} unsupported")
    if type_mask & MASK_FORCE and (type_mask & MASK_ACC) != MASK_ACC:
        raise SetpointError("SET_POSITION_TARGET_LOCAL_NED force not supported")
    p = _field(pos, (type_mask & MASK_POS) == MASK_POS)
    v = _field(vel, (type_mask & MASK_VEL) == MASK_VEL)
    a = _field(acc, (type_mask & MASK_ACC) == MASK_ACC)
    # Partially ignored vectors: PX4 checks the bits one by one.
    for bit in range(3):
        if type_mask & (1 << bit):
            p[bit] = np.nan
        if type_mask & (1 << (bit + 3)):
            v[bit] = np.nan
        if type_mask & (1 << (bit + 6)):
            a[bit] = np.nan
    if frame == FRAME_BODY_NED:
        p[:] = np.nan
        c, s = math.cos(heading_rad), math.sin(heading_rad)
        v = np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])
        a = np.array([c * a[0] - s * a[1], s * a[0] + c * a[1], a[2]])
    if not (np.isfinite(p).any() or np.isfinite(v).any() or np.isfinite(a).any()):
        raise SetpointError("SET_POSITION_TARGET_LOCAL_NED invalid")
    return Reference(p, v, a, _scalar(yaw, bool(type_mask & MASK_YAW)),
                     _scalar(yaw_rate, bool(type_mask & MASK_YAW_RATE)))
