"""The simulated X3 base: command handling like the board, wheel dynamics, slip, collisions.

Command path (research/hardware.md §1.3, §1.5): the body command is clamped to the library's
range (|vx|, |vy| <= 1 m/s, |wz| <= 5 rad/s), truncated to mm/s and mrad/s like the 0x12 frame,
turned into wheel speeds by the firmware's inverse kinematics and clamped per wheel to ±1 m/s.
The board keeps the last command forever (no watchdog: safety is the supervisor's job).
Each wheel then follows its target at a limited acceleration. The ground moves the body by
slightly less than the wheels turned (rolling-radius error, per-wheel slip as a mean-reverting
random walk, much more slip when strafing), so encoder odometry drifts as on the real robot.
A disc footprint collides with walls, furniture, doors and people: a step that would overlap is not
taken (the robot stops at contact while its wheels keep turning, so odometry runs on); one contact
counts once in `collisions` (and in `collisions_by_kind` under what it hit) until the robot has been
clear of everything for 0.25 s.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from robot.core import kinematics
from robot.core.clock import Clock
from robot.devices import LinkState, LinkStatus, Twist

ROBOT_RADIUS_M = 0.17  # disc around the 0.30 × 0.25 m X3 footprint used for collisions and planning
COLLISION_KINDS = ("wall", "furniture", "door", "person")

# blocker(x0, y0, x1, y1, radius): what a step of the disc from (x0, y0) to (x1, y1) runs into
# (one of COLLISION_KINDS), or None when the step is free
Blocker = Callable[[float, float, float, float, float], "str | None"]


@dataclass(frozen=True)
class MotionParams:
    """Physical parameters of the simulated base (defaults: an X3 on an office floor)."""

    dt_s: float = 0.005  # fixed physics step
    radius_m: float = ROBOT_RADIUS_M
    max_vx: float = 1.0  # library input range (the config's robot.max_* may be lower)
    max_vy: float = 1.0
    max_wz: float = 5.0
    wheel_accel_mps2: float = 2.0  # motor PID acceleration limit per wheel
    brake_decel_mps2: float = 3.0  # all-zero frame: braking stop
    rolling_radius_error: float = -0.008  # effective / nominal wheel radius - 1 (rollers compress)
    wheel_slip_mean: float = 0.01  # fraction of each wheel's rim travel lost to the floor
    wheel_slip_sigma: float = 0.02  # stationary spread of the per-wheel slip random walk
    wheel_slip_tau_s: float = 4.0  # its correlation time
    strafe_slip_mean: float = 0.07  # extra loss of sideways motion (mecanum rollers)
    strafe_slip_sigma: float = 0.02
    spin_slip_mean: float = 0.03  # loss of rotation (only the encoders see it; the gyro is true)
    slip_update_s: float = 0.04  # how often the slip processes take a step


def board_command(cmd: Twist, max_vx: float, max_vy: float, max_wz: float) -> Twist:
    """What the board executes for `cmd`: clamped to the range, truncated like the 0x12 frame."""

    def trunc(v: float, lim: float) -> float:
        if not math.isfinite(v):
            v = 0.0
        v = max(-lim, min(lim, v))
        return math.trunc(v * 1000.0) / 1000.0

    return Twist(trunc(cmd.vx, max_vx), trunc(cmd.vy, max_vy), trunc(cmd.wz, max_wz))


class MotionModel:
    """Wheel speeds, slip and the true body pose, advanced by `step` at a fixed dt."""

    def __init__(
        self,
        params: MotionParams,
        start: tuple[float, float, float],
        rng: np.random.Generator,
        blocker: Blocker,
    ) -> None:
        self.p = params
        self.x, self.y, self.yaw = start  # yaw unwrapped
        self.wheels = [0.0, 0.0, 0.0, 0.0]  # actual rim speeds m/s (M1 LF, M2 LR, M3 RF, M4 RR)
        self.target = [0.0, 0.0, 0.0, 0.0]
        self.braking = False
        self.travel = [0.0, 0.0, 0.0, 0.0]  # cumulative rim travel, metres (what encoders count)
        self.vx = self.vy = self.wz = 0.0  # true body twist
        self.ax = self.ay = 0.0  # true body-frame acceleration (incl. centripetal)
        self.blocked = False
        self.collisions = 0
        self.collisions_by_kind = dict.fromkeys(COLLISION_KINDS, 0)
        self._blocker = blocker
        self._rng = rng
        self._noise: list[float] = []
        self._slip = [params.wheel_slip_mean] * 4
        self._strafe = params.strafe_slip_mean
        self._steps_per_slip = max(1, round(params.slip_update_s / params.dt_s))
        self._step_count = 0
        self._steps_between_collisions = max(1, round(0.25 / params.dt_s))
        self._free_steps = self._steps_between_collisions
        a = math.exp(-params.slip_update_s / params.wheel_slip_tau_s)
        self._ou_a = a
        self._ou_b = math.sqrt(1.0 - a * a)

    def set_command(self, cmd: Twist) -> None:
        """Target wheel speeds for a board-executed command (see `board_command`)."""
        wheels = kinematics.clamp_wheels(kinematics.inverse(cmd.vx, cmd.vy, cmd.wz))
        self.target = [float(w) for w in wheels]
        self.braking = cmd.is_zero()

    def _normal(self) -> float:
        if not self._noise:
            self._noise = self._rng.standard_normal(4096).tolist()
        return self._noise.pop()

    def _update_slip(self) -> None:
        p, a, b = self.p, self._ou_a, self._ou_b
        for i in range(4):
            self._slip[i] = (
                p.wheel_slip_mean
                + a * (self._slip[i] - p.wheel_slip_mean)
                + b * (p.wheel_slip_sigma * self._normal())
            )
        self._strafe = (
            p.strafe_slip_mean
            + a * (self._strafe - p.strafe_slip_mean)
            + b * (p.strafe_slip_sigma * self._normal())
        )

    def step(self) -> None:
        """Advance one physics step of `dt_s`."""
        p = self.p
        dt = p.dt_s
        self._step_count += 1
        if self._step_count % self._steps_per_slip == 0:
            self._update_slip()
        dv = (p.brake_decel_mps2 if self.braking else p.wheel_accel_mps2) * dt
        w = self.wheels
        for i in range(4):
            e = self.target[i] - w[i]
            w[i] += dv if e > dv else (-dv if e < -dv else e)
            self.travel[i] += w[i] * dt
        # ground motion: what the wheels did, minus slip (forward kinematics inlined for speed)
        s = self._slip
        g1, g2, g3, g4 = w[0] * (1 - s[0]), w[1] * (1 - s[1]), w[2] * (1 - s[2]), w[3] * (1 - s[3])
        k = 1.0 + p.rolling_radius_error
        vx = k * (g1 + g2 + g3 + g4) / 4.0
        vy = k * (-g1 + g2 + g3 - g4) / 4.0 * (1.0 - self._strafe)
        wz = k * (-g1 - g2 + g3 + g4) / (4.0 * kinematics.APB_M) * (1.0 - p.spin_slip_mean)
        mid = self.yaw + 0.5 * wz * dt
        c, sn = math.cos(mid), math.sin(mid)
        nx = self.x + (vx * c - vy * sn) * dt
        ny = self.y + (vx * sn + vy * c) * dt
        hit = self._blocker(self.x, self.y, nx, ny, p.radius_m) if (vx != 0.0 or vy != 0.0) else None
        if hit is not None:
            if self._free_steps >= self._steps_between_collisions:
                self.collisions += 1  # a new contact, not the same one chattering
                self.collisions_by_kind[hit] += 1
            self.blocked = True
            self._free_steps = 0
            vx = vy = 0.0  # stopped at contact; the wheels keep turning (and slipping)
        else:
            self.blocked = False
            self._free_steps += 1
            self.x, self.y = nx, ny
        self.yaw += wz * dt
        self.ax = (vx - self.vx) / dt - wz * vy
        self.ay = (vy - self.vy) / dt + wz * vx
        self.vx, self.vy, self.wz = vx, vy, wz


class SimBase:
    """`robot.devices.Base` for the simulator: records what it was sent, as a board would execute it."""

    name = "sim-base"

    def __init__(
        self, motion: MotionModel, clock: Clock, max_vx: float = 1.0, max_vy: float = 1.0, max_wz: float = 5.0
    ) -> None:
        self._motion = motion
        self._clock = clock
        self._lim = (max_vx, max_vy, max_wz)
        self._lock = threading.Lock()
        self.commands = 0  # frames received (velocity and stop)
        self.last_command: Twist = Twist()  # as executed (clamped, truncated)
        self.last_command_ns: int | None = None
        self.closed = False

    def send_velocity(self, cmd: Twist) -> None:
        """Execute `cmd` from the next physics step on, until another command arrives."""
        executed = board_command(cmd, *self._lim)
        with self._lock:
            if self.closed:
                return
            self.commands += 1
            self.last_command = executed
            self.last_command_ns = self._clock.now_ns()
            self._motion.set_command(executed)

    def stop(self) -> None:
        """All-zero frame: the board brakes to a stop."""
        self.send_velocity(Twist())

    def link(self) -> LinkStatus:
        if self.closed:
            return LinkStatus(LinkState.DISCONNECTED, self.last_command_ns, "simulated base (closed)")
        return LinkStatus(LinkState.OK, self.last_command_ns, "simulated X3 base")

    def close(self) -> None:
        """Stop, then refuse further commands (idempotent)."""
        if not self.closed:
            self.stop()
            with self._lock:
                self.closed = True
