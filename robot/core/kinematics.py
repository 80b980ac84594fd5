"""X3 mecanum kinematics (research/hardware.md §1.5), pure functions shared by sim and drivers.

Wheel order M1 = left front, M2 = left rear, M3 = right front, M4 = right rear. Wheel speeds are
linear rim speeds in m/s; x forward, y left, wz counter-clockwise (REP-103).
"""

from __future__ import annotations

import numpy as np

APB_M = 0.164555  # MECANUM_APB: (ROBOT_WIDTH 169.0 + ROBOT_LENGTH 160.11) / 2 mm
WHEEL_CLAMP_MPS = 1.0  # firmware clamps each wheel to ±1000 mm/s (X3)
WHEEL_CIRCUMFERENCE_M = 0.204203  # MECANUM_CIRCLE_MM (π × 65 mm)
COUNTS_PER_REV = 1320  # ENCODER_CIRCLE_330: 30:1 gear × 11 lines × 4 edges


def inverse(vx: float, vy: float, wz: float, apb: float = APB_M) -> np.ndarray:
    """Body velocity → wheel speeds [M1, M2, M3, M4] (firmware `Mecanum_Ctrl`)."""
    spin = wz * apb
    return np.array([vx - vy - spin, vx + vy - spin, vx + vy + spin, vx - vy + spin])


def forward(wheels: np.ndarray, apb: float = APB_M) -> tuple[float, float, float]:
    """Wheel speeds [M1, M2, M3, M4] → body (vx, vy, wz) (firmware `Motion_Get_Speed`)."""
    m1, m2, m3, m4 = (float(w) for w in wheels)
    vx = (m1 + m2 + m3 + m4) / 4.0
    vy = (-m1 + m2 + m3 - m4) / 4.0
    wz = (-m1 - m2 + m3 + m4) / (4.0 * apb)
    return vx, vy, wz


def clamp_wheels(wheels: np.ndarray, limit: float = WHEEL_CLAMP_MPS) -> np.ndarray:
    """Clamp each wheel independently, as the firmware does (this distorts combined motions)."""
    return np.clip(wheels, -limit, limit)


def counts_to_metres(
    counts: np.ndarray | int,
    counts_per_rev: int = COUNTS_PER_REV,
    circumference_m: float = WHEEL_CIRCUMFERENCE_M,
) -> np.ndarray:
    """Encoder counts → wheel travel in metres."""
    return np.asarray(counts, dtype=float) * (circumference_m / counts_per_rev)
