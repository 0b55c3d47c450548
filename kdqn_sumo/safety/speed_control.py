"""The speed commands beside the MPC (paper Alg. 3): the PID fallback of the MPC
(:class:`PidSpeedController`) and the ``--no-mpc`` target-speed command
(:func:`target_speed_acceleration`). Pure, no SUMO; they read only the MPC's configuration.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from kdqn_sumo.safety.mpc_problem import MpcConfig


@dataclass
class PidSpeedController:
    """Speed PID of Alg. 3's fallback: u = kp e + ki int(e) + kd de/dt, e = v* - v [m/s].

    The output is clipped to [a_min, a_max]; the integral only grows while the output is not
    saturated (anti-windup). ``dt`` [s] is the period between calls.
    """

    kp: float  # [1/s]
    ki: float  # [1/s^2]
    kd: float  # [-]
    a_min: float  # [m/s^2]
    a_max: float  # [m/s^2]
    dt: float  # [s]
    _integral: float = field(default=0.0, repr=False)  # [m]
    _prev_error: float | None = field(default=None, repr=False)  # [m/s]

    @classmethod
    def from_config(cls, cfg: MpcConfig) -> PidSpeedController:
        return cls(cfg.pid_kp, cfg.pid_ki, cfg.pid_kd, cfg.a_min, cfg.a_max, cfg.dt)

    def reset(self) -> None:
        self._integral = 0.0
        self._prev_error = None

    def __call__(self, speed: float, v_target: float) -> float:
        """Acceleration command [m/s^2] for this period."""
        e = v_target - speed
        de = 0.0 if self._prev_error is None else (e - self._prev_error) / self.dt
        self._prev_error = e
        raw = self.kp * e + self.ki * (self._integral + e * self.dt) + self.kd * de
        u = min(self.a_max, max(self.a_min, raw))
        if u == raw:  # not saturated: integrate
            self._integral += e * self.dt
        return u


def target_speed_acceleration(speed: float, v_target: float, cfg: MpcConfig, step: float) -> float:
    """The ``--no-mpc`` command [m/s^2]: reach v* in one step of ``step`` [s], within the limits."""
    return min(cfg.a_max, max(cfg.a_min, (v_target - speed) / step))


__all__ = ["PidSpeedController", "target_speed_acceleration"]
