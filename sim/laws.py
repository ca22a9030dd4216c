"""The valve's physics laws, for Python callers (theory, diagnosis, tests).

These are thin wrappers over the C functions in `native/valve_laws.c`: the
MuJoCo plugin and the Python side evaluate one implementation of each law.
Equations (docs/physics.md sections 2-3):

    e   = R tan(beta) theta - x                               servo-screw error
    h_A = clip(h0 + e cos(beta), 0, 2 r_d),  h_B = clip(h0 - e cos(beta), 0, 2 r_d)
    A(h) = r_d^2 acos(1 - h/r_d) - (r_d - h) sqrt(2 r_d h - h^2)   crescent area
    Q = C_d A sign(dp) sqrt(2 |dp| / rho)                      orifice flow
    A_L x' = Q_A - Q_B - G_l p_c                               continuity -> p_c
    T_e = T_m sin(Z (theta_m - theta_r))                       paper Eq. 5

and the fidelity options of docs/physics.md 6.2 (flow force, laminar transition,
clearance geometry, phase currents with back-EMF, breakaway friction, backlash's
dead zone, cavitation); each wrapper's docstring gives its equation.
"""
from __future__ import annotations

import ctypes
import math

import numpy as np

from .native import BridgeParams, library
from .parameters import ValveParameters


def bridge_params(p: ValveParameters, leakage: float = 0.0, Re_c: float = 0.0,
                  jet_coef: float = 0.0) -> BridgeParams:
    """The C laws' bridge parameters: leak G_l, laminar_transition's Re_c (0: turbulent
    law) and flow_force's k_f 2 C_d cos(phi_j) (0: no jet force)."""
    return BridgeParams(p.R, p.r_d, p.beta, p.h0, p.C_d, p.rho, p.p_s, leakage, math.cos(p.beta),
                        Re_c, p.mu, jet_coef)


def jet_coefficient(p: ValveParameters, phi_j: float, k_f: float) -> float:
    """k_f 2 C_d cos(phi_j): F = jet_coef A(h) |dp| for each crescent (docs/physics.md 6.2)."""
    return k_f * 2.0 * p.C_d * math.cos(phi_j)


def crescent_area(h, r_d: float):
    """Circular-segment area A(h) of a hole of radius r_d overlapped to height h [m^2]."""
    f = library().v2d_crescent_area
    return np.vectorize(lambda v: f(float(v), r_d), otypes=[float])(h) if np.ndim(h) else f(float(h), r_d)


def crescent_chord(h, r_d: float):
    """dA/dh = 2 sqrt(2 r_d h - h^2) [m]."""
    f = library().v2d_crescent_chord
    return np.vectorize(lambda v: f(float(v), r_d), otypes=[float])(h) if np.ndim(h) else f(float(h), r_d)


def opening_heights(p: ValveParameters, e: float) -> tuple[float, float]:
    """(h_A, h_B) for the servo-screw error e [m]."""
    a, b = ctypes.c_double(), ctypes.c_double()
    library().v2d_opening_heights(ctypes.byref(bridge_params(p)), float(e), ctypes.byref(a), ctypes.byref(b))
    return a.value, b.value


def orifice_flow(C_d: float, area: float, dp: float, rho: float) -> float:
    return library().v2d_orifice_flow(C_d, area, dp, rho)


def chamber_pressure(p: ValveParameters, e: float, spool_velocity: float = 0.0,
                     leakage: float = 0.0, Re_c: float = 0.0) -> tuple[float, float]:
    """Incompressible chamber pressure p_c [Pa] and K_c = -d(Q_A-Q_B-G_l p_c)/dp_c
    (laminar_transition's orifice law when Re_c > 0)."""
    kc = ctypes.c_double()
    pc = library().v2d_chamber_pressure(ctypes.byref(bridge_params(p, leakage, Re_c)), float(e),
                                        float(spool_velocity), 0.5 * p.p_s, ctypes.byref(kc))
    return pc, kc.value


def chamber_net_inflow(p: ValveParameters, e: float, p_c: float, leakage: float = 0.0,
                       Re_c: float = 0.0, *, bridge: BridgeParams | None = None) -> float:
    """Q_A - Q_B - G_l p_c [m^3/s] at the error e and chamber pressure p_c. `bridge`: the
    struct bridge_params(p, leakage, Re_c), when a caller that asks many times (a root
    search) has built it once."""
    bp = bridge_params(p, leakage, Re_c) if bridge is None else bridge
    return library().v2d_chamber_net_inflow(ctypes.byref(bp), float(e), float(p_c), None)


def crescent_perimeter(h: float, r_d: float) -> float:
    """Wetted perimeter of the crescent, arc plus chord: 2 r_d acos(1 - h/r_d) + 2 sqrt(2 r_d h - h^2) [m]."""
    return library().v2d_crescent_perimeter(float(h), r_d)


def laminar_orifice_flow(p: ValveParameters, h: float, dp: float, Re_c: float) -> float:
    """laminar_transition (docs/physics.md 6.2; Simscape's orifices): the flow of a crescent
    opened to h under the drop dp,
    Q = C_d A sqrt(2/rho) dp / (dp^2 + p_cr^2)^(1/4),  p_cr = (rho/2) (Re_c nu / (C_d D_H))^2,
    D_H = 4 A/P, nu = mu/rho [m^3/s]."""
    area = crescent_area(h, p.r_d)
    return library().v2d_orifice_flow_laminar(p.C_d, area, crescent_perimeter(h, p.r_d), float(dp), p.rho,
                                              p.mu, Re_c)


def flow_force(p: ValveParameters, e: float, p_c: float, phi_j: float = 1.2043,
               k_f: float = 1.0) -> tuple[float, float]:
    """flow_force (docs/physics.md 6.2; Merritt 5-3): the jets' axial force on the slide and
    torque on the spool rotation at the error e and chamber pressure p_c,
    F_flow,x = cos(beta) (F_A - F_B),  T_flow,theta = -R sin(beta) (F_A - F_B),
    F_A = k_f 2 C_d A(h_A) |p_s - p_c| cos(phi_j),  F_B = k_f 2 C_d A(h_B) |p_c| cos(phi_j)."""
    bp = bridge_params(p, jet_coef=jet_coefficient(p, phi_j, k_f))
    net = library().v2d_jet_force(ctypes.byref(bp), float(e), float(p_c), None, None)
    return math.cos(p.beta) * net, -p.R * math.sin(p.beta) * net


def breakaway_friction(T_s: float, T_f: float, w_s: float, w: float) -> tuple[float, float]:
    """breakaway_friction (docs/physics.md 6.2): the torque
    -[sqrt(2e) (T_s - T_f) exp(-(w/w_s)^2) (w/w_s) + T_f tanh(10 sqrt(2) w/w_s)] [N m]
    and its slope -dT/dw [N m s/rad] (negative on the falling Stribeck branch)."""
    slope = ctypes.c_double()
    torque = library().v2d_breakaway_friction(T_s, T_f, w_s, float(w), ctypes.byref(slope))
    return torque, slope.value


def dead_zone(phi: float, half_width: float) -> float:
    """coupling_backlash's spring law dz(phi, a): phi - a above a, phi + a below -a, 0 between."""
    return library().v2d_dead_zone(float(phi), half_width)


def clearance_geometry(p: ValveParameters, l_land: float) -> tuple[float, float, float]:
    """clearance_geometry (docs/physics.md 6.2; Merritt 4-5): the annulus leak coefficient
    G = pi 2R delta^3/(12 mu l_land) [m^3/(s Pa)], and the Couette shear of the film,
    b_x = mu pi 2R l_land/delta [N s/m], B_s = b_x R^2 [N m s/rad]."""
    g, bx, bs = ctypes.c_double(), ctypes.c_double(), ctypes.c_double()
    library().v2d_clearance_geometry(p.R, p.delta, p.mu, l_land, ctypes.byref(g), ctypes.byref(bx),
                                     ctypes.byref(bs))
    return g.value, bx.value, bs.value


def phase_currents(tau_e: float, h: float, command, emf, now) -> tuple[tuple, tuple]:
    """One step of i' = (i_cmd - i)/tau_e + g with i_cmd and the back-EMF drive g held
    (coil_lag, voltage_drive): the normalised currents (i_A, i_B) at the step's end and
    their mean over the step."""
    arr = ctypes.c_double * 2
    nxt, mean = arr(), arr()
    library().v2d_phase_currents(tau_e, h, arr(*command), arr(*emf), arr(*now), nxt, mean)
    return tuple(nxt), tuple(mean)


def phase_current_hat_means(breakpoints, angles, Z: int, tau_e: float, rest, centres,
                            half_width: float) -> np.ndarray:
    """The drive's normalised phase currents (i_A, i_B) and the field angle theta_m, each
    averaged with the hat weight (w - |t - c|)/w^2 over [c - w, c + w] for every centre c
    (the leapfrog step's input, docs/physics.md 8). The field is piecewise constant
    (angles[j] on [breakpoints[j], breakpoints[j+1])); the currents are the ideal drive's
    (cos, sin)(Z theta_m) for tau_e = 0, else the coil_lag law i' = (i_cmd - i)/tau_e
    integrated exactly from `rest` at t = 0 (and `rest` before). Returns (n, 3)."""
    bp = np.ascontiguousarray(breakpoints, dtype=float)
    ang = np.ascontiguousarray(angles, dtype=float)
    c = np.ascontiguousarray(centres, dtype=float)
    if len(bp) != len(ang) + 1:
        raise ValueError("phase_current_hat_means: one more breakpoint than angles needed")
    out = np.empty((len(c), 3))
    ptr = ctypes.POINTER(ctypes.c_double)
    rest_arr = (ctypes.c_double * 2)(*rest)
    library().v2d_phasor_hat_means(bp.ctypes.data_as(ptr), ang.ctypes.data_as(ptr), len(ang), int(Z),
                                   float(tau_e), rest_arr, c.ctypes.data_as(ptr), len(c),
                                   float(half_width), out.ctypes.data_as(ptr))
    return out


def back_emf(emf_gain: float, Z: int, rotor_angle: float, rotor_velocity: float) -> tuple[float, float]:
    """voltage_drive's loop 3: g = emf_gain theta_r' (sin(Z theta_r), -cos(Z theta_r)),
    emf_gain = K_b^2/(L_ph T_m) [1/rad]."""
    g = (ctypes.c_double * 2)()
    library().v2d_back_emf(emf_gain, int(Z), float(rotor_angle), float(rotor_velocity), g)
    return g[0], g[1]


def cavitating_pressure(p: ValveParameters, e: float, spool_velocity: float, cavity_volume: float,
                        h: float, p_v: float, leakage: float = 0.0) -> tuple[float, float]:
    """cavitation (docs/physics.md 6.2), one backward-Euler step of the cavity: the chamber
    pressure max(p*, p_v), p* the continuity root for the demand A_L x' + V_cav/h, and the
    cavity volume at the step's end [m^3] (0 unless p* < p_v)."""
    kc, kx, nxt = ctypes.c_double(), ctypes.c_double(), ctypes.c_double()
    pc = library().v2d_cavitating_pressure(ctypes.byref(bridge_params(p, leakage)), float(e),
                                           float(spool_velocity), float(cavity_volume), h, p_v,
                                           0.5 * p.p_s, ctypes.byref(kc), ctypes.byref(kx),
                                           ctypes.byref(nxt))
    return pc, nxt.value


def quasi_static_spool_velocity(p: ValveParameters, e: float, x: float = 0.0,
                                leakage: float = 0.0) -> float:
    """Spool velocity x' at which the bridge force balances the spring and the
    right-end pressure (massless spool, incompressible oil): A_L p_c(e, x') =
    A_R p_s + k_a x + b_x x'. Solved by bracketing on x'."""
    from scipy.optimize import brentq

    area_l = p.end_area

    def residual(v):
        pc, _ = chamber_pressure(p, e, v, leakage)
        return area_l * pc - 0.5 * area_l * p.p_s - p.k_a * x - p.b_x * v

    bound = 10.0
    return brentq(residual, -bound, bound, xtol=1e-15, rtol=1e-13)


def stepper_torque(T_m: float, Z: int, field_angle: float, rotor_angle: float) -> float:
    """T_e = T_m sin(Z (theta_m - theta_r)) through the phase-current form (Eq. 5)."""
    za = Z * field_angle
    return library().v2d_stepper_torque(T_m, int(Z), math.cos(za), math.sin(za), rotor_angle)


def null_flow_gain(p: ValveParameters) -> float:
    """K_q = 2 C_d * chord(h0) * sqrt(p_s/rho): flow gain per unit opening at the null
    (both crescents together, p_c = p_s/2)."""
    return 2.0 * p.C_d * crescent_chord(p.h0, p.r_d) * math.sqrt(p.p_s / p.rho)


def valve_time_constant(p: ValveParameters) -> float:
    """First-principles tau_v = A_L / (K_q cos(beta)) (docs/physics.md section 3; paper
    Eq. 1-2 with its radicand misprint corrected)."""
    return p.end_area / (null_flow_gain(p) * math.cos(p.beta))


def hydraulic_damping_at_null(p: ValveParameters) -> float:
    """A_L^2 / K_c at the null [N s/m]: the stiff part the integrator must treat implicitly."""
    _, kc = chamber_pressure(p, 0.0, 0.0)
    return p.end_area**2 / kc
