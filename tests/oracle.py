"""An independent reference solution of the valve (docs/physics.md sections 2-4, 6, 7).

Written from docs/physics.md alone, for the tests: it imports nothing of valve2d
(no laws, no C plugin, no controller). It accepts valve2d's `ValveParameters` (or
any object with the same attribute names) and effects as `Effect` objects, as
sidecar dicts `{"effect": name, "params": {...}}` or as one dict
`{name: {param: value}}`. It re-derives

* the rate limiter from `theta_c[-1] = theta_c0` and the PWM between adjacent
  steps (section 4): the field angle theta_m(t) as constant pieces;
* the stepper, coupling and spool rotation (section 2, 6):

      J_r theta_r'' = T_e - B_r theta_r' - T_coupling - T_d sin(4 Z theta_r)
      J_s theta''   = T_coupling - B_s theta' - T_f tanh(theta'/0.01) + T_bf(theta') - T_L + T_flow,theta
      T_coupling = k_t dz(theta_r - theta, b_l/2) + c_t (theta_r' - theta')        (coupling_backlash)
      T_e = T_m sin(Z (theta_m - theta_r))                               (paper Eq. 5)
          = T_m (i_B cos(Z theta_r) - i_A sin(Z theta_r))                (coil_lag, voltage_drive)
      i' = (i_cmd - i)/tau_e [+ K_b^2/(L_ph T_m) theta_r' (sin, -cos)(Z theta_r)]   (voltage_drive)
      T_bf(w) = -[sqrt(2e)(T_s - T_f) exp(-(w/w_s)^2) w/w_s + T_f tanh(10 sqrt(2) w/w_s)]

* the hydraulic bridge with the spool mass kept (section 3, 6):

      e = R tan(beta) theta - x,  h_A = clip(h0 + e cos(beta)),  h_B = clip(h0 - e cos(beta))
      Q = C_d A(h) sqrt(2/rho) sgn(dp) sqrt(|dp|)                          (turbulent)
      Q = C_d A(h) sqrt(2/rho) dp / (dp^2 + p_cr^2)^(1/4)                  (laminar_transition)
      A_L x' = Q_A - Q_B - (G_l + G_clearance) p_c    (incompressible: p_c by brentq at every RHS call)
      p_c' = bulk_modulus / max(V_0 + A_L x, 1e-3 V_0) (Q_A - Q_B - Q_leak - A_L x')   (oil_compressibility)
      m_s x'' = A_L p_c - A_R p_s - k_a x - b_x x' - F_c tanh(x'/1e-4) + F_flow,x
      F_flow,x = cos(beta) (F_A - F_B),  T_flow,theta = -R sin(beta) (F_A - F_B)         (flow_force)
      cavitation: p_c = p_v and V_cav' = A_L x' - (Q_A - Q_B - Q_leak)(p_v) while the cavity is open

* the sensors (section 6): y_meas(t) = k y_f(t - tau), y_f' = 2 pi f (y - y_f)
  integrated as states with the valve;
* the rest state of section 7: every run starts at the static equilibrium under
  its effects with the field standing at theta_c0 (`rest_command`).

The stiff system is integrated with scipy's Radau or LSODA at a tight tolerance,
piecewise between the PWM edges (the field is constant on each piece and the
solver restarts at every edge), and between events where the model's right-hand
side is not smooth: the edges of the backlash dead band (a restart) and the
opening and closing of the vapour cavity (a change of the pressure law). The
`valve` experiment imposes theta(t) and integrates only the slide (and p_c when
compressible).

Readings of docs/physics.md this file had to choose (see also the tests):

* `valve` experiment at rest: section 7 speaks of the digital valve; the imposed
  angle before t = 0 is `rest_command` (0 by default) and the slide starts at its
  static equilibrium there, with the spool angle imposed.
* `oil_compressibility` with `cavitation`: the cavity opens when the compressible
  p_c falls to p_v, and p_c is held at p_v while it is open.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

_FRICTION_SPEED_RAD_S = 0.01   # rotary_friction regularisation (docs/physics.md 6.1)
_FRICTION_SPEED_M_S = 1e-4     # spool_friction regularisation (docs/physics.md 6.1)
_MIN_VOLUME_FRAC = 1e-3        # the compressible chamber is never taken below 1e-3 V_0 (6.1)
_MAX_EVENTS_PER_PIECE = 200    # guard against a chattering event

# every effect of docs/physics.md section 6 and its parameters' defaults
# (None: required; "nominal": the nominal parameter of the same name)
EFFECT_PARAMETERS: dict[str, dict[str, float | str | None]] = {
    "rotary_friction": {"T_f": None},
    "load_torque": {"T_L": None},
    "detent_torque": {"T_d": None},
    "coil_lag": {"tau_e": None},
    "coupling_compliance": {"k_t": None},
    "clearance_leakage": {"G_l": None},
    "supply_pressure": {"p_s": "nominal"},
    "oil_compressibility": {"bulk_modulus": "nominal"},
    "spool_friction": {"F_c": None},
    "sensor_delay": {"tau_x": 0.0, "tau_theta": 0.0},
    "sensor_gain": {"k_x": 1.0, "k_theta": 1.0},
    "flow_force": {"phi_j": 1.2043, "k_f": 1.0},
    "laminar_transition": {"Re_c": 12.0},
    "clearance_geometry": {"l_land": None},
    "voltage_drive": {"R_ph": None, "L_ph": None, "K_b": 0.09, "K_e": None},
    "breakaway_friction": {"T_s": None, "T_f": None, "w_s": 0.1},
    "coupling_backlash": {"b_l": None},
    "sensor_lowpass": {"f_x": 0.0, "f_theta": 0.0},
    "cavitation": {"p_v": -1e5},
}


# ---------------------------------------------------------------------------
# laws (re-derived from docs/physics.md; deliberately not shared with the simulator)
# ---------------------------------------------------------------------------
def segment_area(h: float, r_d: float) -> float:
    """A(h) = r_d^2 acos(1 - h/r_d) - (r_d - h) sqrt(2 r_d h - h^2), h clipped to [0, 2 r_d]."""
    h = min(max(h, 0.0), 2.0 * r_d)
    return r_d * r_d * math.acos(min(max(1.0 - h / r_d, -1.0), 1.0)) - (r_d - h) * math.sqrt(
        max(2.0 * r_d * h - h * h, 0.0))


def segment_chord(h: float, r_d: float) -> float:
    """c(h) = dA/dh = 2 sqrt(2 r_d h - h^2)."""
    if h <= 0.0 or h >= 2.0 * r_d:
        return 0.0
    return 2.0 * math.sqrt(2.0 * r_d * h - h * h)


def segment_perimeter(h: float, r_d: float) -> float:
    """Wetted perimeter P(h) = 2 r_d acos(1 - h/r_d) + c(h) (arc plus chord), h clipped."""
    h = min(max(h, 0.0), 2.0 * r_d)
    return 2.0 * r_d * math.acos(min(max(1.0 - h / r_d, -1.0), 1.0)) + segment_chord(h, r_d)


def dead_zone(phi: float, half_width: float) -> float:
    """dz(phi, a) = phi - a (phi > a), 0 (|phi| <= a), phi + a (phi < -a)."""
    if phi > half_width:
        return phi - half_width
    if phi < -half_width:
        return phi + half_width
    return 0.0


def breakaway_torque(w: float, T_s: float, T_f: float, w_s: float) -> float:
    """T_bf(w) of breakaway_friction (docs/physics.md 6.2, Simscape's Rotational Friction
    without its viscous part): a torque on the spool rotation."""
    r = w / w_s
    return -(math.sqrt(2.0 * math.e) * (T_s - T_f) * math.exp(-r * r) * r
             + T_f * math.tanh(10.0 * math.sqrt(2.0) * r))


def _signed_sqrt(v: float) -> float:
    return math.copysign(math.sqrt(abs(v)), v)


# ---------------------------------------------------------------------------
# the controller (docs/physics.md section 4), re-derived
# ---------------------------------------------------------------------------
def rate_limited_command(params, u_samples, theta_c0: float = 0.0) -> np.ndarray:
    """theta_c[k] = theta_c[k-1] + clip(u_k - theta_c[k-1], +-theta_v), clipped to +-N_0 dtheta,
    from theta_c[-1] = theta_c0 (itself clipped to the stroke)."""
    limit = params.N_0 * params.dtheta
    c, out = min(max(float(theta_c0), -limit), limit), []
    for u in np.asarray(u_samples, dtype=float):
        c = c + min(max(u - c, -params.theta_v), params.theta_v)
        c = min(max(c, -limit), limit)
        out.append(c)
    return np.array(out)


def field_pieces(params, command, duration: float, mode: str = "pwm", theta_c0: float = 0.0):
    """The field angle theta_m as constant pieces [(t0, t1, theta_m)] over [0, duration],
    with the controller's sample times and rate-limited commands."""
    T, dth = params.T, params.dtheta
    n_samples = int(math.floor(duration / T + 1e-9)) + 1
    tk = np.arange(n_samples) * T
    theta_c = rate_limited_command(params, command(tk), theta_c0)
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
def effect_table(effects, params) -> dict[str, dict[str, float]]:
    """{name: {param: value}} with every default of docs/physics.md section 6 filled in."""
    if isinstance(effects, dict):
        items = [(name, dict(values)) for name, values in effects.items()]
    else:
        items = []
        for e in effects:
            if isinstance(e, dict):
                items.append((e["effect"], dict(e.get("params", {}))))
            else:
                items.append((e.name, dict(e.params)))
    table = {}
    for name, values in items:
        if name not in EFFECT_PARAMETERS:
            raise ValueError(f"oracle: unknown effect {name!r}")
        if name in table:
            raise ValueError(f"oracle: effect {name!r} given twice")
        spec = EFFECT_PARAMETERS[name]
        unknown = set(values) - set(spec)
        if unknown:
            raise ValueError(f"oracle: effect {name}: unknown parameters {sorted(unknown)}")
        full = {}
        for key, default in spec.items():
            if key in values:
                full[key] = float(values[key])
            elif default is None:
                raise ValueError(f"oracle: effect {name} needs {key}")
            elif default == "nominal":
                full[key] = float(getattr(params, key))
            else:
                full[key] = float(default)
        table[name] = full
    if "coil_lag" in table and "voltage_drive" in table:
        raise ValueError("oracle: coil_lag and voltage_drive both set the phase currents")
    bf = table.get("breakaway_friction")
    if bf and bf["T_f"] > bf["T_s"]:
        raise ValueError("oracle: breakaway_friction needs T_f <= T_s")
    return table


@dataclass(frozen=True)
class Valve:
    """Every constant of the model with its effects resolved (docs/physics.md 5, 6)."""

    # pilot stage
    lead: float            # R tan(beta)
    cos_beta: float
    sin_beta: float
    R: float
    h0: float
    r_d: float
    C_d: float
    rho: float
    mu: float
    p_s: float
    area_l: float          # A_L = pi R^2
    area_r: float          # A_R = A_L / 2
    V_0: float
    m_s: float
    k_a: float
    b_x: float
    F_c: float
    G_leak: float          # G_l + G_clearance
    compressible: bool
    bulk: float
    laminar_Re: float      # 0: turbulent law
    flow_k: float          # k_f 2 C_d cos(phi_j), 0 without flow_force
    cavitation: bool
    p_v: float
    # stepper and coupling
    Z: int
    T_m: float
    J_r: float
    J_s: float
    B_r: float
    B_s: float
    k_t: float
    c_t: float
    b_half: float          # b_l / 2
    T_f: float
    T_L: float
    T_d: float
    breakaway: tuple | None    # (T_s, T_f, w_s)
    currents: str              # "", "coil_lag", "voltage_drive"
    tau_e: float
    emf: float                 # K_b^2 / (L_ph T_m)
    # sensors
    tau_x: float
    tau_theta: float
    k_x: float
    k_theta: float
    f_x: float
    f_theta: float

    @staticmethod
    def build(params, effects=()) -> "Valve":
        eff = effect_table(effects, params)

        def g(name, key, default=0.0):
            return eff[name][key] if name in eff else default

        p_s = g("supply_pressure", "p_s", params.p_s)
        area_l = math.pi * params.R**2
        b_x, B_s, G_leak = params.b_x, params.B_s, g("clearance_leakage", "G_l")
        if "clearance_geometry" in eff:
            l_land = eff["clearance_geometry"]["l_land"]
            circumference = math.pi * 2.0 * params.R
            G_leak += circumference * params.delta**3 / (12.0 * params.mu * l_land)
            if params.delta <= 0.0:
                raise ValueError("oracle: clearance_geometry needs a radial clearance delta > 0")
            b_x = params.mu * circumference * l_land / params.delta
            B_s = b_x * params.R**2
        currents, tau_e, emf = "", 0.0, 0.0
        if "coil_lag" in eff:
            currents, tau_e = "coil_lag", eff["coil_lag"]["tau_e"]
            if tau_e <= 0.0:
                currents = ""
        if "voltage_drive" in eff:
            vd = eff["voltage_drive"]
            currents = "voltage_drive"
            tau_e = vd["L_ph"] / (vd["R_ph"] * (1.0 + vd["K_e"]))
            emf = vd["K_b"] ** 2 / (vd["L_ph"] * params.T_m)
        flow_k = 0.0
        if "flow_force" in eff:
            flow_k = eff["flow_force"]["k_f"] * 2.0 * params.C_d * math.cos(eff["flow_force"]["phi_j"])
        bf = eff.get("breakaway_friction")
        p_v = g("cavitation", "p_v", -math.inf)
        if "cavitation" in eff and not p_v < 0.5 * p_s:
            raise ValueError("oracle: cavitation needs p_v < p_s/2")
        return Valve(
            lead=params.R * math.tan(params.beta), cos_beta=math.cos(params.beta),
            sin_beta=math.sin(params.beta), R=params.R, h0=params.h0, r_d=params.r_d,
            C_d=params.C_d, rho=params.rho, mu=params.mu, p_s=p_s, area_l=area_l,
            area_r=0.5 * area_l, V_0=area_l * params.L_V, m_s=params.m_s, k_a=params.k_a, b_x=b_x,
            F_c=g("spool_friction", "F_c"), G_leak=G_leak,
            compressible="oil_compressibility" in eff,
            bulk=g("oil_compressibility", "bulk_modulus", params.bulk_modulus),
            laminar_Re=g("laminar_transition", "Re_c"), flow_k=flow_k,
            cavitation="cavitation" in eff, p_v=p_v,
            Z=int(params.Z), T_m=params.T_m, J_r=params.J_g - params.J_s, J_s=params.J_s,
            B_r=params.B_r, B_s=B_s, k_t=g("coupling_compliance", "k_t", params.k_t), c_t=params.c_t,
            b_half=0.5 * g("coupling_backlash", "b_l"), T_f=g("rotary_friction", "T_f"),
            T_L=g("load_torque", "T_L"), T_d=g("detent_torque", "T_d"),
            breakaway=(bf["T_s"], bf["T_f"], bf["w_s"]) if bf else None,
            currents=currents, tau_e=tau_e, emf=emf,
            tau_x=g("sensor_delay", "tau_x"), tau_theta=g("sensor_delay", "tau_theta"),
            k_x=g("sensor_gain", "k_x", 1.0), k_theta=g("sensor_gain", "k_theta", 1.0),
            f_x=g("sensor_lowpass", "f_x"), f_theta=g("sensor_lowpass", "f_theta"),
        )

    # ---- the bridge ------------------------------------------------------------
    def openings(self, e: float) -> tuple[float, float]:
        de = e * self.cos_beta
        return self.h0 + de, self.h0 - de

    def orifice(self, h: float) -> tuple[float, float]:
        """(C_d A(h) sqrt(2/rho), p_cr) of a crescent of height h; p_cr = 0: turbulent law."""
        area = segment_area(h, self.r_d)
        k = self.C_d * area * math.sqrt(2.0 / self.rho)
        if self.laminar_Re <= 0.0 or area <= 0.0:
            return k, 0.0
        d_h = 4.0 * area / segment_perimeter(h, self.r_d)
        return k, 0.5 * self.rho * (self.laminar_Re * (self.mu / self.rho) / (self.C_d * d_h)) ** 2

    @staticmethod
    def _flow(orifice: tuple[float, float], dp: float) -> float:
        k, p_cr = orifice
        if p_cr == 0.0:
            return k * _signed_sqrt(dp)
        return k * dp / (dp * dp + p_cr * p_cr) ** 0.25

    def orifice_flow(self, h: float, dp: float) -> float:
        """Q through a crescent of height h under the drop dp (turbulent or laminar_transition)."""
        return self._flow(self.orifice(h), dp)

    def _net(self, hole_a, hole_b, p_c: float) -> float:
        return self._flow(hole_a, self.p_s - p_c) - self._flow(hole_b, p_c) - self.G_leak * p_c

    def net_inflow(self, e: float, p_c: float) -> float:
        """Q_A - Q_B - Q_leak [m^3/s] into the chamber."""
        h_a, h_b = self.openings(e)
        return self._net(self.orifice(h_a), self.orifice(h_b), p_c)

    def continuity_pressure(self, e: float, demand: float) -> float:
        """p_c with Q_A - Q_B - Q_leak = demand (= A_L x'); the left side decreases in p_c."""
        h_a, h_b = self.openings(e)
        hole_a, hole_b = self.orifice(h_a), self.orifice(h_b)
        if hole_a[0] + hole_b[0] <= 0.0 and self.G_leak <= 0.0:
            raise ValueError("both holes shut: the incompressible chamber is locked")

        def residual(p):
            return self._net(hole_a, hole_b, p) - demand

        lo, hi, span = 0.0, self.p_s, self.p_s
        while residual(lo) < 0.0:
            lo -= span
            span *= 2.0
        span = self.p_s
        while residual(hi) > 0.0:
            hi += span
            span *= 2.0
        return brentq(residual, lo, hi, xtol=1e-7, rtol=1e-15, maxiter=200)

    def flow_force(self, e: float, p_c: float) -> tuple[float, float]:
        """(F_flow,x [N], T_flow,theta [N m]) of flow_force (docs/physics.md 6.2)."""
        if self.flow_k == 0.0:
            return 0.0, 0.0
        h_a, h_b = self.openings(e)
        f_a = self.flow_k * segment_area(h_a, self.r_d) * abs(self.p_s - p_c)
        f_b = self.flow_k * segment_area(h_b, self.r_d) * abs(p_c)
        return self.cos_beta * (f_a - f_b), -self.R * self.sin_beta * (f_a - f_b)

    def slide_force(self, e: float, x: float, v: float, p_c: float) -> float:
        """Everything on the slide: m_s x''."""
        f_flow, _ = self.flow_force(e, p_c)
        return (self.area_l * p_c - self.area_r * self.p_s - self.k_a * x - self.b_x * v
                - self.F_c * math.tanh(v / _FRICTION_SPEED_M_S) + f_flow)

    # ---- the rotation ------------------------------------------------------------
    def spring_torque(self, phi: float) -> float:
        """The coupling's spring torque k_t dz(phi, b_l/2)."""
        return self.k_t * dead_zone(phi, self.b_half)

    def spool_friction_torque(self, w: float) -> float:
        torque = -self.T_f * math.tanh(w / _FRICTION_SPEED_RAD_S) if self.T_f else 0.0
        if self.breakaway:
            torque += breakaway_torque(w, *self.breakaway)
        return torque

    # ---- the rest state (docs/physics.md 7) -----------------------------------------
    def slide_rest(self, theta: float) -> tuple[float, float]:
        """(x, p_c) of the still slide at the spool angle theta: slide force balance and
        continuity with x' = 0."""
        def balance(e):
            p = self.continuity_pressure(e, 0.0)
            return self.slide_force(e, self.lead * theta - e, 0.0, p)

        span = (self.h0 + 2.0 * self.r_d) / self.cos_beta
        lo, hi = -self.h0 / self.cos_beta, self.h0 / self.cos_beta
        while balance(lo) > 0.0 and lo > -span * 64:
            lo -= span
        while balance(hi) < 0.0 and hi < span * 64:
            hi += span
        e = brentq(balance, lo, hi, xtol=1e-18, rtol=1e-15, maxiter=200)
        return self.lead * theta - e, self.continuity_pressure(e, 0.0)

    def rotor_rest(self, theta_m0: float, coupling_torque: float) -> float:
        """theta_r with T_m sin(Z (theta_m0 - theta_r)) - T_d sin(4 Z theta_r) = T_coupling,
        continued from the effect-free null theta_r = theta_m0 (docs/physics.md 7)."""
        Z, T_m = self.Z, self.T_m
        th = theta_m0
        for lam in np.linspace(0.0, 1.0, 21)[1:]:
            for _ in range(60):
                g = T_m * math.sin(Z * (theta_m0 - th)) - lam * (
                    self.T_d * math.sin(4 * Z * th) + coupling_torque)
                dg = -Z * T_m * math.cos(Z * (theta_m0 - th)) - lam * 4 * Z * self.T_d * math.cos(4 * Z * th)
                if dg >= 0.0:
                    raise ValueError("oracle: no stable rest angle of the rotor connected to the null")
                step = g / dg
                th -= step
                if abs(step) < 1e-16 * max(1.0, abs(th)):
                    break
            else:
                raise ValueError("oracle: the rotor's rest angle did not converge")
        return th

    def twist_for(self, coupling_torque: float) -> float:
        """The coupling twist carrying a spring torque: backlash taken up in its direction,
        centred when it carries none."""
        if coupling_torque == 0.0:
            return 0.0
        return coupling_torque / self.k_t + math.copysign(self.b_half, coupling_torque)

    def rest_digital(self, theta_m0: float) -> dict[str, float]:
        """The static equilibrium of section 7 with the field at theta_m0."""
        torque, theta_r, theta, x, p = self.T_L, theta_m0, theta_m0, 0.0, 0.5 * self.p_s
        for _ in range(200):
            theta_r = self.rotor_rest(theta_m0, torque)
            theta = theta_r - self.twist_for(torque)
            x, p = self.slide_rest(theta)
            _, t_flow = self.flow_force(self.lead * theta - x, p)
            new = self.T_L - t_flow
            if abs(new - torque) <= 1e-15 * self.T_m:
                break
            torque = new
        else:
            raise ValueError("oracle: the rest state's torque balance did not converge")
        return {"theta_r": theta_r, "theta": theta, "x": x, "p_c": p,
                "i_a": math.cos(self.Z * theta_m0), "i_b": math.sin(self.Z * theta_m0)}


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
    spool_velocity: np.ndarray = None
    rotor_velocity: np.ndarray = None
    spool_angular_velocity: np.ndarray = None
    phase_currents: np.ndarray = None       # (n, 2) i_A, i_B (normalised), None without coil dynamics
    cavity_volume: np.ndarray = None        # V_cav [m^3]
    delivered_volume: np.ndarray = None     # integral of Q_A - Q_B - Q_leak from t = 0 [m^3] (cavitation)
    rest: dict = field(default_factory=dict)
    events: list = field(default_factory=list)   # (t, what)


def oracle_simulate(params, command, duration: float, t_eval, experiment: str = "digital",
                    effects=(), mode: str = "pwm", method: str | None = None, rtol: float = 1e-9,
                    breakpoints=(), rest_command: float = 0.0) -> OracleResult:
    """Integrate the valve over [0, duration] from its rest state and return it at t_eval.

    Parameters
    ----------
    params : ValveParameters (or an object with its attribute names)
    command : callable
        u(t) [rad] for `digital`; the imposed spool angle theta(t) for `valve`.
    duration : float
        [s]
    t_eval : array
        output times in [0, duration].
    experiment : "digital" or "valve"
    effects : dict {name: {param: value}}, or iterable of valve2d Effect or sidecar dicts
    mode : "pwm" or "smooth"
    method : "Radau", "LSODA" or None
        None: LSODA, or Radau when the run has events (backlash, cavitation): the state at
        an event comes from the solver's dense output, which is accurate for Radau's
        collocation polynomial and not for LSODA's (4e-5 NRMSE at rtol 1e-9 with backlash).
    rtol : float
        relative tolerance (absolute tolerances are scaled per state).
    breakpoints : sequence of float
        extra restart times (discontinuities of an imposed theta(t) or of u(t)).
    rest_command : float
        theta_c0 [rad]: the command the valve rests at before t = 0 (docs/physics.md 4, 7);
        for `valve`, the imposed spool angle before t = 0.
    """
    valve = Valve.build(params, effects)
    if experiment not in ("digital", "valve"):
        raise ValueError(f"unknown experiment {experiment}")
    stroke = params.N_0 * params.dtheta
    theta_c0 = min(max(float(rest_command), -stroke), stroke)
    digital = experiment == "digital"
    if method is None:
        method = "Radau" if valve.cavitation or (digital and valve.b_half > 0.0) else "LSODA"

    # ---- state layout ------------------------------------------------------------
    names = ["theta_r", "w_r", "theta", "w", "x", "v"] if digital else ["x", "v"]
    if valve.compressible:
        names.append("p_c")
    if digital and valve.currents:
        names += ["i_a", "i_b"]
    if valve.cavitation:   # the cavity and, for its accounting, the volume delivered by the holes
        names += ["V_cav", "V_in"]
    if valve.f_theta > 0.0:
        names.append("yf_theta")
    if valve.f_x > 0.0:
        names.append("yf_x")
    ix = {n: i for i, n in enumerate(names)}
    scale = {"theta_r": stroke, "w_r": 100.0 * stroke, "theta": stroke, "w": 100.0 * stroke,
             "x": valve.lead * stroke, "v": 100.0 * valve.lead * stroke, "p_c": valve.p_s,
             "i_a": 1.0, "i_b": 1.0, "V_cav": 1e-3 * valve.V_0, "V_in": valve.area_l * valve.lead * stroke,
             "yf_theta": stroke, "yf_x": valve.lead * stroke}
    atol = np.array([rtol * 1e-2 * scale[n] for n in names])

    # ---- rest state (docs/physics.md 7) ----------------------------------------------
    y0 = np.zeros(len(names))
    if digital:
        rest = valve.rest_digital(theta_c0)
        for key in ("theta_r", "theta", "x"):
            y0[ix[key]] = rest[key]
        if valve.currents:
            y0[ix["i_a"]], y0[ix["i_b"]] = rest["i_a"], rest["i_b"]
    else:
        x_rest, p_rest = valve.slide_rest(theta_c0)
        rest = {"theta": theta_c0, "x": x_rest, "p_c": p_rest}
        y0[ix["x"]] = x_rest
    if valve.compressible:
        y0[ix["p_c"]] = rest["p_c"]
    if "yf_theta" in ix:
        y0[ix["yf_theta"]] = rest["theta"]
    if "yf_x" in ix:
        y0[ix["yf_x"]] = rest["x"]

    # ---- right-hand side ---------------------------------------------------------
    window = [0.0, duration]   # the current piece (the imposed theta is evaluated inside it)

    def imposed_theta(t):   # a jump at either end of the piece belongs to the neighbouring piece
        a, b = window
        guard = max(1e-12 * (b - a), 1e-15 * max(1.0, abs(a), abs(b)))
        if b - a <= 2.0 * guard:
            return float(command(0.5 * (a + b)))
        return float(command(min(max(t, a + guard), b - guard)))

    def spool_angle(t, y):
        return y[ix["theta"]] if digital else imposed_theta(t)

    def pressure(e, y, cavity):
        if cavity:
            return valve.p_v
        if valve.compressible:
            return y[ix["p_c"]]
        return valve.continuity_pressure(e, valve.area_l * y[ix["v"]])

    def rhs(t, y, theta_m, cavity):
        dy = np.zeros(len(y))
        x, v = y[ix["x"]], y[ix["v"]]
        th = spool_angle(t, y)
        e = valve.lead * th - x
        p = pressure(e, y, cavity)
        dy[ix["x"]] = v
        dy[ix["v"]] = valve.slide_force(e, x, v, p) / valve.m_s
        if valve.cavitation or valve.compressible:
            inflow = valve.net_inflow(e, p)
            if cavity:
                dy[ix["V_cav"]] = valve.area_l * v - inflow
            elif valve.compressible:
                volume = max(valve.V_0 + valve.area_l * x, _MIN_VOLUME_FRAC * valve.V_0)
                dy[ix["p_c"]] = valve.bulk / volume * (inflow - valve.area_l * v)
            if valve.cavitation:
                dy[ix["V_in"]] = inflow
        if digital:
            th_r, w_r, w = y[ix["theta_r"]], y[ix["w_r"]], y[ix["w"]]
            Z = valve.Z
            if valve.currents:
                i_a, i_b = y[ix["i_a"]], y[ix["i_b"]]
                t_e = valve.T_m * (i_b * math.cos(Z * th_r) - i_a * math.sin(Z * th_r))
                dy[ix["i_a"]] = (math.cos(Z * theta_m) - i_a) / valve.tau_e + valve.emf * w_r * math.sin(Z * th_r)
                dy[ix["i_b"]] = (math.sin(Z * theta_m) - i_b) / valve.tau_e - valve.emf * w_r * math.cos(Z * th_r)
            else:
                t_e = valve.T_m * math.sin(Z * (theta_m - th_r))
            coupling = valve.spring_torque(th_r - th) + valve.c_t * (w_r - w)
            _, t_flow = valve.flow_force(e, p)
            dy[ix["theta_r"]] = w_r
            dy[ix["w_r"]] = (t_e - valve.B_r * w_r - coupling - valve.T_d * math.sin(4 * Z * th_r)) / valve.J_r
            dy[ix["theta"]] = w
            dy[ix["w"]] = (coupling - valve.B_s * w + valve.spool_friction_torque(w) - valve.T_L
                           + t_flow) / valve.J_s
        if "yf_theta" in ix:
            dy[ix["yf_theta"]] = 2.0 * math.pi * valve.f_theta * (th - y[ix["yf_theta"]])
        if "yf_x" in ix:
            dy[ix["yf_x"]] = 2.0 * math.pi * valve.f_x * (x - y[ix["yf_x"]])
        return dy

    # Radau's Jacobian by forward differences over the states the right-hand side depends on
    # (V_cav and V_in are quadratures: scipy's own estimate would grow its step for their zero
    # columns without bound)
    dynamic = [ix[n] for n in names if n not in ("V_cav", "V_in")]
    fd_step = np.array([1.5e-8 * scale[n] for n in names])

    def jacobian(t, y, theta_m, cavity):
        f0 = rhs(t, y, theta_m, cavity)
        jac = np.zeros((len(y), len(y)))
        for j in dynamic:
            h = max(fd_step[j], 1.5e-8 * abs(y[j]))
            shifted = y.copy()
            shifted[j] += h
            jac[:, j] = (rhs(t, shifted, theta_m, cavity) - f0) / h
        return jac

    # ---- events: backlash edges (restart), cavity opening and closing (law change) ----
    v_eps = 1e-12 * valve.V_0

    def event_list(y, cavity, fired):
        """[(function, direction, kind)] for the next integration segment."""
        out = []
        if digital and valve.b_half > 0.0:
            phi = y[ix["theta_r"]] - y[ix["theta"]]
            for k, edge in enumerate((valve.b_half, -valve.b_half)):
                direction = (-fired[1] if fired and fired[0] == ("edge", k)
                             else (1.0 if phi < edge else -1.0))
                out.append((lambda t, yy, *_a, edge=edge: yy[ix["theta_r"]] - yy[ix["theta"]] - edge,
                            direction, ("edge", k)))
        if valve.cavitation:
            if cavity:
                out.append((lambda t, yy, *_a: yy[ix["V_cav"]] - v_eps, -1.0, ("close", 0)))
                out.append((lambda t, yy, *_a: yy[ix["V_cav"]] + v_eps, -1.0, ("close", 1)))
            elif valve.compressible:
                out.append((lambda t, yy, *_a: yy[ix["p_c"]] - valve.p_v, -1.0, ("open", 0)))
            else:
                def opening(t, yy, *_a):
                    e = valve.lead * spool_angle(t, yy) - yy[ix["x"]]
                    return valve.continuity_pressure(e, valve.area_l * yy[ix["v"]]) - valve.p_v
                out.append((opening, -1.0, ("open", 0)))
        return out

    def cavity_should_open(t, y):
        if not valve.cavitation:
            return False
        if valve.compressible:
            return y[ix["p_c"]] < valve.p_v
        e = valve.lead * spool_angle(t, y) - y[ix["x"]]
        return valve.continuity_pressure(e, valve.area_l * y[ix["v"]]) < valve.p_v

    # ---- pieces ------------------------------------------------------------------
    if digital:
        pieces, tk, theta_c = field_pieces(params, command, duration, mode, theta_c0)
        cuts = sorted({b for b in breakpoints if 0.0 < b < duration})
        merged = []   # a field that does not change is no restart (Radau; LSODA is faster restarted)
        for a, b, th_m in pieces:
            if merged and merged[-1][2] == th_m and method == "Radau":
                merged[-1] = (merged[-1][0], b, th_m)
            else:
                merged.append((a, b, th_m))
        pieces = []
        for a, b, th_m in merged:   # split pieces at extra breakpoints
            edges = [a, *[c for c in cuts if a < c < b], b]
            pieces += [(s, t_, th_m) for s, t_ in zip(edges[:-1], edges[1:])]
    else:
        cuts = sorted({0.0, duration, *[b for b in breakpoints if 0.0 < b < duration]})
        pieces = [(a, b, 0.0) for a, b in zip(cuts[:-1], cuts[1:])]
        tk, theta_c = np.zeros(0), np.zeros(0)

    segments = []   # (t0, t1, dense solution, theta_m, cavity, window)
    events = []
    y, cavity, fired = y0, False, None
    for a, b, theta_m in pieces:
        window[:] = [a, b]
        t, count = a, 0
        while t < b - 1e-15 * max(1.0, b):
            if not cavity and cavity_should_open(t, y):
                cavity = True
                y = y.copy()
                y[ix["V_cav"]] = 0.0
                if valve.compressible:
                    y[ix["p_c"]] = valve.p_v
                events.append((t, "cavity opens"))
            specs = event_list(y, cavity, fired)
            funcs = []
            for fn, direction, _kind in specs:
                fn.terminal, fn.direction = True, direction
                funcs.append(fn)
            sol = solve_ivp(rhs, (t, b), y, method=method, rtol=rtol, atol=atol, args=(theta_m, cavity),
                            dense_output=True, events=funcs or None,
                            **({"jac": jacobian} if method == "Radau" else {}))
            if not sol.success:
                raise RuntimeError(f"oracle integration failed on [{t}, {b}]: {sol.message}")
            if sol.t[-1] > t:
                segments.append((t, sol.t[-1], sol.sol, theta_m, cavity, (a, b)))
            y, t, fired = sol.y[:, -1].copy(), sol.t[-1], None
            if sol.status == 1:
                count += 1
                if count > _MAX_EVENTS_PER_PIECE:
                    raise RuntimeError(f"oracle: more than {_MAX_EVENTS_PER_PIECE} events in [{a}, {b}]")
                hit = [k for k, te in enumerate(sol.t_events) if len(te)]
                kind = specs[hit[0]][2]
                if kind[0] == "edge":
                    fired = (kind, specs[hit[0]][1])
                    events.append((t, "backlash edge"))
                elif kind[0] == "close":
                    cavity = False
                    y[ix["V_cav"]] = 0.0
                    events.append((t, "cavity closes"))
                else:
                    cavity = True
                    y[ix["V_cav"]] = 0.0
                    if valve.compressible:
                        y[ix["p_c"]] = valve.p_v
                    events.append((t, "cavity opens"))

    # ---- outputs -----------------------------------------------------------------
    t_eval = np.asarray(t_eval, dtype=float)
    wanted = np.unique(np.concatenate([t_eval, np.clip(t_eval - valve.tau_theta, 0.0, None),
                                       np.clip(t_eval - valve.tau_x, 0.0, None)]))
    starts = np.array([s[0] for s in segments])
    owner = np.clip(np.searchsorted(starts, wanted, side="right") - 1, 0, len(segments) - 1)
    states = np.full((len(wanted), len(names)), np.nan)
    fields = np.zeros(len(wanted))
    pc_w = np.zeros(len(wanted))
    theta_w = np.zeros(len(wanted))
    for j, (t0, t1, dense, theta_m, cav, win) in enumerate(segments):
        sel = np.nonzero(owner == j)[0]
        if not len(sel):
            continue
        states[sel] = np.atleast_2d(dense(np.clip(wanted[sel], t0, t1))).T
        fields[sel] = theta_m
        window[:] = list(win)
        for i in sel:
            th = spool_angle(wanted[i], states[i])
            theta_w[i] = th
            pc_w[i] = pressure(valve.lead * th - states[i, ix["x"]], states[i], cav)
    if np.isnan(states).any():
        raise RuntimeError("oracle: some output times were outside the integrated pieces")

    def at(times, values):
        return np.interp(times, wanted, values)

    x_w = states[:, ix["x"]]
    rotor_w = states[:, ix["theta_r"]] if digital else np.zeros(len(wanted))
    sensed_theta = states[:, ix["yf_theta"]] if "yf_theta" in ix else theta_w
    sensed_x = states[:, ix["yf_x"]] if "yf_x" in ix else x_w
    return OracleResult(
        t=t_eval,
        theta=valve.k_theta * at(np.clip(t_eval - valve.tau_theta, 0.0, None), sensed_theta),
        x=valve.k_x * at(np.clip(t_eval - valve.tau_x, 0.0, None), sensed_x),
        theta_true=at(t_eval, theta_w), x_true=at(t_eval, x_w), rotor_angle=at(t_eval, rotor_w),
        chamber_pressure=at(t_eval, pc_w), field_angle=at(t_eval, fields),
        command_times=tk, command_angle=theta_c,
        spool_velocity=at(t_eval, states[:, ix["v"]]),
        rotor_velocity=at(t_eval, states[:, ix["w_r"]]) if digital else None,
        spool_angular_velocity=at(t_eval, states[:, ix["w"]]) if digital else None,
        phase_currents=(np.column_stack([at(t_eval, states[:, ix["i_a"]]), at(t_eval, states[:, ix["i_b"]])])
                        if "i_a" in ix else None),
        cavity_volume=at(t_eval, states[:, ix["V_cav"]]) if "V_cav" in ix else np.zeros(len(t_eval)),
        delivered_volume=at(t_eval, states[:, ix["V_in"]]) if "V_in" in ix else None,
        rest=rest, events=events,
    )


def nrmse(test, reference) -> float:
    """RMS(test - reference) / RMS(reference)."""
    test, reference = np.asarray(test), np.asarray(reference)
    return float(np.sqrt(np.mean((test - reference) ** 2)) / np.sqrt(np.mean(reference**2)))
