"""Rate-limited microstepping with PWM between adjacent steps (docs/physics.md section 4).

At t_k = k T the controller reads u(t_k) and moves its internal command by at
most theta_v, clipped to the stroke:

    theta_c[k] = theta_c[k-1] + clip(u(t_k) - theta_c[k-1], -theta_v, +theta_v)
    theta_c    = clip(theta_c, -N_0 dtheta, +N_0 dtheta)

With theta_c[k] = (n + d) dtheta, n = floor(theta_c/dtheta), the field stands
at (n+1) dtheta for the first d T of the sample and at n dtheta for the rest
(`pwm`); `smooth` holds theta_m = theta_c[k] over the sample (the paper's
continuous analysis). No computation delay. The limiter starts from the rest
command theta_c[-1] = theta_c0 (0: the null), and before t = 0 the field stands
at theta_c0 on its PWM schedule (docs/physics.md 4, 7).

The controller is open loop (it never reads the valve's state), so the whole
field schedule is computed before the physics runs. For an integration step
centred on t_i (MuJoCo's semi-implicit Euler applies the force evaluated at
t_i over [t_i - h/2, t_i + h/2] in the staggered-velocity reading) the
physics needs the average drive phasor over that window,

    <cos Z theta_m>, <sin Z theta_m>   (the normalised phase currents),

which makes the torque T_m <sin(Z(theta_m - theta_r))> exact however the PWM
edges fall inside the step. The cumulative integral of a piecewise-constant
signal is piecewise linear, so linear interpolation of it at the window ends
is exact.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MODES = ("pwm", "smooth")


@dataclass(frozen=True)
class FieldSchedule:
    """The field angle theta_m(t) as a piecewise-constant signal."""

    breakpoints: np.ndarray   # [s], increasing; value[j] holds on [bp[j], bp[j+1])
    values: np.ndarray        # [rad]
    command_times: np.ndarray  # t_k [s]
    command: np.ndarray       # theta_c[k] [rad], the rate-limited command

    def at(self, t) -> np.ndarray:
        """theta_m at times t (right-continuous)."""
        idx = np.searchsorted(self.breakpoints, np.asarray(t), side="right") - 1
        return self.values[np.clip(idx, 0, len(self.values) - 1)]

    def window_means(self, centres: np.ndarray, width: float, Z: int):
        """Exact means of cos(Z theta_m), sin(Z theta_m) and theta_m over
        [c - width/2, c + width/2] for every centre c."""
        bp = self.breakpoints
        durations = np.diff(bp)
        vals = self.values[:-1]

        def cumulative(signal):
            return np.concatenate([[0.0], np.cumsum(signal * durations)])

        lo, hi = centres - 0.5 * width, centres + 0.5 * width
        out = []
        for signal in (np.cos(Z * vals), np.sin(Z * vals), vals):
            F = cumulative(signal)
            out.append((np.interp(hi, bp, F) - np.interp(lo, bp, F)) / width)
        return tuple(out)


@dataclass(frozen=True)
class RateLimitedMicrostepper:
    """The valve's controller: sample period T, rate limit theta_v per sample."""

    T: float
    theta_v: float
    dtheta: float
    N_0: int
    mode: str = "pwm"

    def __post_init__(self):
        if self.mode not in MODES:
            from valve2d.sim.errors import Valve2dError

            raise Valve2dError(f"unknown controller mode '{self.mode}' (known: {', '.join(MODES)})")

    @classmethod
    def from_parameters(cls, params, mode: str = "pwm") -> "RateLimitedMicrostepper":
        return cls(T=params.T, theta_v=params.theta_v, dtheta=params.dtheta, N_0=params.N_0, mode=mode)

    @property
    def rate_limit(self) -> float:
        """theta_v / T [rad/s]."""
        return self.theta_v / self.T

    def rate_limited_command(self, u_samples: np.ndarray, rest: float = 0.0) -> np.ndarray:
        """theta_c[k] from the sampled command u(t_k), starting from theta_c[-1] = rest
        (sequential: the limiter has memory)."""
        u = np.asarray(u_samples, dtype=float)
        out = np.empty_like(u)
        limit = self.N_0 * self.dtheta
        c = float(rest)
        tv = self.theta_v
        for k, uk in enumerate(u.tolist()):
            step = uk - c
            if step > tv:
                step = tv
            elif step < -tv:
                step = -tv
            c += step
            if c > limit:
                c = limit
            elif c < -limit:
                c = -limit
            out[k] = c
        return out

    def schedule(self, command, duration: float, rest: float = 0.0) -> FieldSchedule:
        """The field schedule for `command` (a callable u(t) on arrays) over [0, duration],
        the limiter and the field starting from the rest command theta_c0 = `rest` [rad]."""
        n_samples = int(np.floor(duration / self.T + 1e-9)) + 1
        tk = np.arange(n_samples) * self.T
        theta_c = self.rate_limited_command(command(tk), rest)
        if self.mode == "smooth":
            bp = np.concatenate([[-1.0], tk, [tk[-1] + self.T]])
            values = np.concatenate([[rest], theta_c, [theta_c[-1]]])
            return FieldSchedule(bp, values, tk, theta_c)
        q = theta_c / self.dtheta
        n = np.floor(q)
        d = q - n
        edges = tk + d * self.T
        bp = np.empty(2 * n_samples + 2)
        values = np.empty(2 * n_samples + 2)
        bp[0], values[0] = -1.0, rest           # the field rests at theta_c0 before t = 0
        bp[1:-1:2], values[1:-1:2] = tk, (n + 1) * self.dtheta
        bp[2:-1:2], values[2:-1:2] = edges, n * self.dtheta
        bp[-1], values[-1] = tk[-1] + self.T, n[-1] * self.dtheta
        q0 = rest / self.dtheta
        n0 = np.floor(q0)
        if q0 != n0:
            # theta_c0 between two steps: its PWM schedule over the sample before t = 0
            pre_bp = [-1.0, -self.T, -self.T + (q0 - n0) * self.T]
            pre_values = [n0 * self.dtheta, (n0 + 1) * self.dtheta, n0 * self.dtheta]
            bp = np.concatenate([pre_bp, bp[1:]])
            values = np.concatenate([pre_values, values[1:]])
        return FieldSchedule(bp, values, tk, theta_c)
