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
"""
from __future__ import annotations

import ctypes
import math

import numpy as np

from .native import BridgeParams, library
from .parameters import ValveParameters


def bridge_params(p: ValveParameters, leakage: float = 0.0) -> BridgeParams:
    return BridgeParams(p.R, p.r_d, p.beta, p.h0, p.C_d, p.rho, p.p_s, leakage, math.cos(p.beta))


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
                     leakage: float = 0.0) -> tuple[float, float]:
    """Incompressible chamber pressure p_c [Pa] and K_c = -d(Q_A-Q_B-G_l p_c)/dp_c."""
    kc = ctypes.c_double()
    pc = library().v2d_chamber_pressure(ctypes.byref(bridge_params(p, leakage)), float(e),
                                        float(spool_velocity), 0.5 * p.p_s, ctypes.byref(kc))
    return pc, kc.value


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
