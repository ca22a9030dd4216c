"""An independent reference solution of the valve (docs/physics.md sections 2-4, 6).

Written from docs/physics.md alone, for the tests: it imports nothing of
valve2d.sim.laws, the C plugin or the controller. It re-derives

* the rate limiter and the PWM between adjacent steps (section 4), giving the
  field angle theta_m(t) as a list of constant pieces;
* the stepper, coupling and spool rotation (section 2):

      J_r theta_r'' = T_e - B_r theta_r' - k_t (theta_r - theta) - c_t (theta_r' - theta') - T_d sin(4 Z theta_r)
      J_s theta''   = k_t (theta_r - theta) + c_t (theta_r' - theta') - B_s theta' - T_f tanh(theta'/0.01) - T_L
      T_e = T_m sin(Z (theta_m - theta_r))                 (paper Eq. 5; coil_lag: phase currents)

* the hydraulic bridge with the spool mass kept (section 3):

      e = R tan(beta) theta - x,  h_A = clip(h0 + e cos(beta)),  h_B = clip(h0 - e cos(beta))
      A(h) = r_d^2 acos(1 - h/r_d) - (r_d - h) sqrt(2 r_d h - h^2)
      Q_A = C_d A(h_A) sgn(p_s - p_c) sqrt(2 |p_s - p_c| / rho),  Q_B = C_d A(h_B) sgn(p_c) sqrt(2 |p_c| / rho)
      A_L x' = Q_A - Q_B - G_l p_c        (incompressible: p_c found by brentq at every RHS call)
      p_c' = bulk_modulus / (V_0 + A_L x) (Q_A - Q_B - G_l p_c - A_L x')   (oil_compressibility)
      m_s x'' = A_L p_c - A_R p_s - k_a x - b_x x' - F_c tanh(x'/1e-4)

The stiff system is integrated with scipy's Radau (or LSODA) at a tight
tolerance, piecewise between the PWM edges (the field is constant on each piece
and the solver restarts at every edge). The `valve` experiment imposes theta(t)
and integrates only x, x' (and p_c when compressible).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

_FRICTION_SPEED_RAD_S = 0.01   # rotary_friction regularisation (docs/physics.md 6)
_FRICTION_SPEED_M_S = 1e-4     # spool_friction regularisation (docs/physics.md 6)


# ---------------------------------------------------------------------------
# laws (re-derived from docs/physics.md; deliberately not shared with the simulator)
# ---------------------------------------------------------------------------
def segment_area(h: float, r_d: float) -> float:
    """A(h) = r_d^2 acos(1 - h/r_d) - (r_d - h) sqrt(2 r_d h - h^2), h clipped to [0, 2 r_d]."""
    h = min(max(h, 0.0), 2.0 * r_d)
    return r_d * r_d * math.acos(min(max(1.0 - h / r_d, -1.0), 1.0)) - (r_d - h) * math.sqrt(
        max(2.0 * r_d * h - h * h, 0.0))


def segment_chord(h: float, r_d: float) -> float:
    """dA/dh = 2 sqrt(2 r_d h - h^2)."""
    if h <= 0.0 or h >= 2.0 * r_d:
        return 0.0
    return 2.0 * math.sqrt(2.0 * r_d * h - h * h)


def _signed_sqrt(v: float) -> float:
    return math.copysign(math.sqrt(abs(v)), v)


@dataclass(frozen=True)
class _Bridge:
    """The pilot stage's constants for the RHS."""

    lead: float        # R tan(beta)
    cos_beta: float
    h0: float
    r_d: float
    orifice: float     # C_d sqrt(2/rho)
    p_s: float
    area_l: float
    G_l: float

    def areas(self, e: float) -> tuple[float, float]:
        de = e * self.cos_beta
        return segment_area(self.h0 + de, self.r_d), segment_area(self.h0 - de, self.r_d)

    def net_inflow(self, a_a: float, a_b: float, p_c: float) -> float:
        """Q_A - Q_B - G_l p_c [m^3/s]."""
        return self.orifice * (a_a * _signed_sqrt(self.p_s - p_c) - a_b * _signed_sqrt(p_c)) - self.G_l * p_c

    def pressure(self, e: float, spool_velocity: float) -> float:
        """Incompressible p_c: root of Q_A - Q_B - G_l p_c = A_L x' (decreasing in p_c)."""
        a_a, b_b = self.areas(e)
        if a_a + b_b <= 0.0 and self.G_l <= 0.0:
            raise ValueError("both holes shut: the incompressible chamber is locked")
        demand = self.area_l * spool_velocity

        def residual(p):
            return self.net_inflow(a_a, b_b, p) - demand

        lo, hi = 0.0, self.p_s
        span = self.p_s
        while residual(lo) < 0.0:
            lo -= span
            span *= 2.0
        span = self.p_s
        while residual(hi) > 0.0:
            hi += span
            span *= 2.0
        return brentq(residual, lo, hi, xtol=1e-7, rtol=1e-15, maxiter=200)


# ---------------------------------------------------------------------------
# the controller (docs/physics.md section 4), re-derived
# ---------------------------------------------------------------------------
def rate_limited_command(params, u_samples) -> np.ndarray:
    """theta_c[k] = theta_c[k-1] + clip(u_k - theta_c[k-1], +-theta_v), clipped to +-N_0 dtheta."""
    limit = params.N_0 * params.dtheta
    c, out = 0.0, []
    for u in np.asarray(u_samples, dtype=float):
        c = c + min(max(u - c, -params.theta_v), params.theta_v)
        c = min(max(c, -limit), limit)
        out.append(c)
    return np.array(out)


def field_pieces(params, command, duration: float, mode: str = "pwm"):
    """The field angle theta_m as constant pieces [(t0, t1, theta_m)] over [0, duration],
    with the controller's sample times and rate-limited commands."""
    T, dth = params.T, params.dtheta
    n_samples = int(math.floor(duration / T + 1e-9)) + 1
    tk = np.arange(n_samples) * T
    theta_c = rate_limited_command(params, command(tk))
    pieces = []
    ends = np.minimum(np.append(tk[1:], tk[-1] + T), duration)
    for k, c in enumerate(theta_c):
        t0, t1 = tk[k], ends[k]   # contiguous pieces: each ends where the next starts
        if t1 <= t0:
            continue
        if mode == "smooth":
            pieces.append((t0, t1, float(c)))
            continue
        q = c / dth
        if abs(q - round(q)) < 1e-9:
            q = float(round(q))
        n = math.floor(q)
        d = q - n
        edge = t0 + d * T
        if edge <= t0 + 1e-13:
            pieces.append((t0, t1, n * dth))
        elif edge >= t1 - 1e-13:
            pieces.append((t0, t1, (n + 1) * dth))
        else:
            pieces += [(t0, edge, (n + 1) * dth), (edge, t1, n * dth)]
    return pieces, tk, theta_c


# ---------------------------------------------------------------------------
# effects
# ---------------------------------------------------------------------------
_SUPPORTED = {"rotary_friction", "load_torque", "detent_torque", "coil_lag", "coupling_compliance",
              "clearance_leakage", "supply_pressure", "oil_compressibility", "spool_friction",
              "sensor_delay", "sensor_gain"}


def _effect_table(effects) -> dict[str, dict[str, float]]:
    if isinstance(effects, dict):
        table = {k: dict(v) for k, v in effects.items()}
    else:
        table = {e.name: dict(e.params) for e in effects}
    unknown = set(table) - _SUPPORTED
    if unknown:
        raise ValueError(f"oracle does not model {sorted(unknown)}")
    return table


@dataclass
class OracleResult:
    t: np.ndarray
    theta: np.ndarray             # measured (after sensor effects)
    x: np.ndarray
    theta_true: np.ndarray
    x_true: np.ndarray
    rotor_angle: np.ndarray
    chamber_pressure: np.ndarray
    field_angle: np.ndarray
    command_times: np.ndarray
    command_angle: np.ndarray     # theta_c[k] at command_times


def oracle_simulate(params, command, duration: float, t_eval, experiment: str = "digital",
                    effects=(), mode: str = "pwm", method: str = "LSODA", rtol: float = 1e-9,
                    breakpoints=()) -> OracleResult:
    """Integrate the valve over [0, duration] and return it at the times t_eval.

    Parameters
    ----------
    params : ValveParameters
    command : callable
        u(t) [rad] for `digital`; the imposed spool angle theta(t) for `valve`.
    duration : float
        [s]
    t_eval : array
        output times in [0, duration].
    experiment : "digital" or "valve"
    effects : dict {name: {param: value}} or iterable of valve2d Effect
    mode : "pwm" or "smooth"
    method : "Radau" or "LSODA"
    rtol : float
        relative tolerance (absolute tolerances are scaled per state).
    breakpoints : sequence of float
        extra restart times (discontinuities of an imposed theta(t)).
    """
    eff = _effect_table(effects)
    g = lambda name, key, default=0.0: eff.get(name, {}).get(key, default)  # noqa: E731
    p_s = g("supply_pressure", "p_s", params.p_s)
    k_t = g("coupling_compliance", "k_t", params.k_t)
    bulk = g("oil_compressibility", "bulk_modulus", params.bulk_modulus)
    compressible = "oil_compressibility" in eff
    T_f, T_L = g("rotary_friction", "T_f"), g("load_torque", "T_L")
    T_d, tau_e = g("detent_torque", "T_d"), g("coil_lag", "tau_e")
    F_c, G_l = g("spool_friction", "F_c"), g("clearance_leakage", "G_l")
    tau_x, tau_theta = g("sensor_delay", "tau_x"), g("sensor_delay", "tau_theta")
    k_x, k_theta = g("sensor_gain", "k_x", 1.0), g("sensor_gain", "k_theta", 1.0)

    area_l = math.pi * params.R**2
    area_r = 0.5 * area_l
    V_0 = area_l * params.L_V
    bridge = _Bridge(lead=params.R * math.tan(params.beta), cos_beta=math.cos(params.beta),
                     h0=params.h0, r_d=params.r_d, orifice=params.C_d * math.sqrt(2.0 / params.rho),
                     p_s=p_s, area_l=area_l, G_l=G_l)
    J_s = params.J_s
    J_r = params.J_g - params.J_s
    Z, T_m = params.Z, params.T_m
    m_s, k_a, b_x = params.m_s, params.k_a, params.b_x
    B_r, B_s, c_t = params.B_r, params.B_s, params.c_t

    def spool_axial(e, x, v, p_c_state):
        """(x'', p_c, p_c') of the pilot stage."""
        if compressible:
            p_c = p_c_state
            a_a, a_b = bridge.areas(e)
            dp = bulk / max(V_0 + area_l * x, 1e-3 * V_0) * (bridge.net_inflow(a_a, a_b, p_c) - area_l * v)
        else:
            p_c = bridge.pressure(e, v)
            dp = 0.0
        force = area_l * p_c - area_r * p_s - k_a * x - b_x * v - F_c * math.tanh(v / _FRICTION_SPEED_M_S)
        return force / m_s, p_c, dp

    # state layouts
    if experiment == "digital":
        names = ["theta_r", "w_r", "theta", "w", "x", "v"]
    elif experiment == "valve":
        names = ["x", "v"]
    else:
        raise ValueError(f"unknown experiment {experiment}")
    if compressible:
        names.append("p_c")
    if experiment == "digital" and tau_e > 0.0:
        names += ["i_a", "i_b"]
    ix = {n: i for i, n in enumerate(names)}
    y0 = np.zeros(len(names))
    if compressible:
        y0[ix["p_c"]] = 0.5 * p_s
    if "i_a" in ix:
        y0[ix["i_a"]] = 1.0   # field at theta_m = 0 before t = 0
    stroke = params.N_0 * params.dtheta
    scale = {"theta_r": stroke, "w_r": 100.0 * stroke, "theta": stroke, "w": 100.0 * stroke,
             "x": bridge.lead * stroke, "v": 100.0 * bridge.lead * stroke, "p_c": p_s,
             "i_a": 1.0, "i_b": 1.0}
    atol = np.array([rtol * 1e-2 * scale[n] for n in names])

    def rhs_digital(t, y, theta_m):
        th_r, w_r, th, w, x, v = y[:6]
        if tau_e > 0.0:
            i_a, i_b = y[ix["i_a"]], y[ix["i_b"]]
            t_e = T_m * (i_b * math.cos(Z * th_r) - i_a * math.sin(Z * th_r))
        else:
            t_e = T_m * math.sin(Z * (theta_m - th_r))
        twist = k_t * (th_r - th) + c_t * (w_r - w)
        acc_r = (t_e - B_r * w_r - twist - T_d * math.sin(4.0 * Z * th_r)) / J_r
        acc_s = (twist - B_s * w - T_f * math.tanh(w / _FRICTION_SPEED_RAD_S) - T_L) / J_s
        e = bridge.lead * th - x
        acc_x, _, dp = spool_axial(e, x, v, y[ix["p_c"]] if compressible else 0.0)
        out = [w_r, acc_r, w, acc_s, v, acc_x]
        if compressible:
            out.append(dp)
        if tau_e > 0.0:
            out += [(math.cos(Z * theta_m) - i_a) / tau_e, (math.sin(Z * theta_m) - i_b) / tau_e]
        return out

    def rhs_valve(t, y, _unused):
        x, v = y[0], y[1]
        e = bridge.lead * float(command(t)) - x
        acc_x, _, dp = spool_axial(e, x, v, y[ix["p_c"]] if compressible else 0.0)
        return [v, acc_x, dp] if compressible else [v, acc_x]

    if experiment == "digital":
        pieces, tk, theta_c = field_pieces(params, command, duration, mode)
        rhs = rhs_digital
    else:
        cuts = sorted({0.0, duration, *[b for b in breakpoints if 0.0 < b < duration]})
        pieces = [(a, b, 0.0) for a, b in zip(cuts[:-1], cuts[1:])]
        tk, theta_c = np.zeros(0), np.zeros(0)
        rhs = rhs_valve

    # the times at which the true state is needed (sensor delay: earlier times too)
    t_eval = np.asarray(t_eval, dtype=float)
    wanted = np.unique(np.concatenate([t_eval, np.clip(t_eval - tau_theta, 0.0, None),
                                       np.clip(t_eval - tau_x, 0.0, None)]))
    states = np.full((len(wanted), len(names)), np.nan)
    fields = np.zeros(len(wanted))
    y = y0
    owner = np.searchsorted([a for a, _, _ in pieces], wanted, side="right") - 1
    for j, (a, b, theta_m) in enumerate(pieces):
        sel = np.nonzero(owner == j)[0]
        sol = solve_ivp(rhs, (a, b), y, method=method, rtol=rtol, atol=atol, args=(theta_m,),
                        dense_output=bool(len(sel)))
        if not sol.success:
            raise RuntimeError(f"oracle integration failed on [{a}, {b}]: {sol.message}")
        if len(sel):
            states[sel] = sol.sol(wanted[sel]).T
            fields[sel] = theta_m
        y = sol.y[:, -1]
    if np.isnan(states).any():
        raise RuntimeError("oracle: some output times were outside the integrated pieces")

    if experiment == "digital":
        theta_w, rotor_w = states[:, ix["theta"]], states[:, ix["theta_r"]]
    else:
        theta_w = np.asarray(command(wanted), dtype=float) * np.ones(len(wanted))
        rotor_w = np.zeros(len(wanted))
    x_w = states[:, ix["x"]]
    if compressible:
        pc_w = states[:, ix["p_c"]]
    else:
        pc_w = np.array([bridge.pressure(bridge.lead * th - xx, vv)
                         for th, xx, vv in zip(theta_w, x_w, states[:, ix["v"]])])

    def at(times, values):
        return np.interp(times, wanted, values)

    theta_true, x_true = at(t_eval, theta_w), at(t_eval, x_w)
    return OracleResult(
        t=t_eval,
        theta=k_theta * at(np.clip(t_eval - tau_theta, 0.0, None), theta_w),
        x=k_x * at(np.clip(t_eval - tau_x, 0.0, None), x_w),
        theta_true=theta_true, x_true=x_true, rotor_angle=at(t_eval, rotor_w),
        chamber_pressure=at(t_eval, pc_w), field_angle=at(t_eval, fields),
        command_times=tk, command_angle=theta_c,
    )


def nrmse(test, reference) -> float:
    """RMS(test - reference) / RMS(reference)."""
    test, reference = np.asarray(test), np.asarray(reference)
    return float(np.sqrt(np.mean((test - reference) ** 2)) / np.sqrt(np.mean(reference**2)))
