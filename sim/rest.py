"""The valve at rest: the static equilibrium every run starts from (docs/physics.md section 7).

Before a recording the valve sits still with the field standing at the rest field
theta_m0 = theta_c0 (the `rest_command`). With every velocity zero the regularised
frictions exert nothing and the unknowns theta_r, theta, x, p_c solve

    rotor:       T_m sin(Z (theta_m0 - theta_r)) - T_d sin(4 Z theta_r) - T_spring(theta_r - theta) = 0
    spool:       T_spring(theta_r - theta) - T_L + T_flow,theta(e, p_c) = 0
    slide:       A_L p_c - A_R p_s - k_a x + F_flow,x(e, p_c) = 0
    continuity:  Q_A(h_A, p_c) - Q_B(h_B, p_c) - Q_leak(p_c) = 0,      e = R tan(beta) theta - x

with T_spring = k_t dz(phi, b_l/2) (coupling_backlash; k_t phi without it). It is
solved in nested one-dimensional problems, each with a unique root on the branch
connected to the null of the effect-free valve:

* for a spool angle theta, continuity gives p_c(e) (the C law at x' = 0) and the slide
  balance, strictly decreasing in x, gives x (bracketed where both holes are open);
* the spool then needs the coupling torque T_c = T_L - T_flow,theta; the rotor balance
  gives theta_r (closed form asin without detent, else continued from T_d = 0 within
  half a tooth pitch of theta_m0); the coupling's twist phi = dz^-1(T_c/k_t) (the play
  taken up in the direction of T_c, centred when T_c = 0) gives theta = theta_r - phi;
* the two are iterated to a fixed point (a strong contraction: T_c depends on theta
  only through the tiny rest error e).

On the `valve` experiment theta is imposed (its rest value is the rest command) and
only x, p_c are solved; the stepper idles with its field at 0.
"""
from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass

from scipy.optimize import brentq

from . import laws
from .errors import Valve2dError
from .model import PhysicsSetup

_THETA_TOL_RAD = 1e-15
_NULL_SHIFTING = ("T_L", "G_l")   # numerics whose non-zero value moves the rest off the null


@dataclass(frozen=True)
class RestState:
    """The valve at rest (docs/physics.md 7)."""

    field_angle: float        # theta_m0 [rad]
    rotor_angle: float        # theta_r [rad]
    spool_angle: float        # theta [rad] (imposed on the valve experiment)
    x: float                  # [m]
    chamber_pressure: float   # p_c [Pa]
    currents: tuple[float, float]   # normalised phase currents (cos Z theta_m0, sin Z theta_m0)


def rest_state(setup: PhysicsSetup, experiment: str = "digital", rest_command: float = 0.0) -> RestState:
    """The static equilibrium of section 7 for the valve of `setup` with the field (digital)
    or the imposed spool angle (valve) at `rest_command` [rad]."""
    p, n = setup.params, setup.numerics
    if rest_command == 0.0 and not any(n[k] != 0.0 for k in _NULL_SHIFTING):
        # every other law vanishes at the null (the jets cancel, the holes' flows balance at
        # p_s/2, frictions and detent are zero at rest): the null is the equilibrium exactly
        return RestState(0.0, 0.0, 0.0, 0.0, 0.5 * p.p_s, (1.0, 0.0))
    bridge = _StaticBridge(setup)
    if experiment == "valve":
        x, p_c, _ = bridge.slide(rest_command)
        return RestState(0.0, 0.0, rest_command, x, p_c, (1.0, 0.0))
    theta_m0 = rest_command
    theta = theta_m0
    for _ in range(100):
        x, p_c, jet = bridge.slide(theta)
        coupling = n["T_L"] + p.R * math.sin(p.beta) * jet        # T_c = T_L - T_flow,theta
        rotor = _rotor_angle(theta_m0, coupling, p.T_m, p.Z, n["T_d"])
        twist = coupling / p.k_t
        if coupling != 0.0:
            twist += math.copysign(0.5 * setup.backlash, coupling)
        new = rotor - twist
        if abs(new - theta) <= _THETA_TOL_RAD:
            theta = new
            break
        theta = new
    else:
        raise Valve2dError("no rest state: the static equilibrium of docs/physics.md section 7 "
                           "did not converge")
    x, p_c, _ = bridge.slide(theta)
    za = p.Z * theta_m0
    return RestState(theta_m0, rotor, theta, x, p_c, (math.cos(za), math.sin(za)))


class _StaticBridge:
    """Continuity at rest (x' = 0) and the slide's static balance, from the C laws."""

    def __init__(self, setup: PhysicsSetup):
        self.p, n = setup.params, setup.numerics
        self.leak, self.Re_c, self.jet = n["G_l"], n["Re_c"], n["jet_coef"]
        self.bp = laws.bridge_params(self.p, self.leak, self.Re_c, self.jet)

    def pressure_and_jet(self, e: float) -> tuple[float, float]:
        p_c, _ = laws.chamber_pressure(self.p, e, 0.0, self.leak, self.Re_c)
        jet = laws.library().v2d_jet_force(ctypes.byref(self.bp), e, p_c, None, None) if self.jet else 0.0
        return p_c, jet

    def slide(self, theta: float) -> tuple[float, float, float]:
        """(x, p_c, F_A - F_B) at rest for the spool angle theta."""
        p = self.p
        lead, cos_b = p.screw_lead, math.cos(p.beta)

        def residual(x):
            p_c, jet = self.pressure_and_jet(lead * theta - x)
            return p.end_area * p_c - 0.5 * p.end_area * p.p_s - p.k_a * x + cos_b * jet

        # the root has both holes open: |e| cos(beta) < h0
        span = p.h0 / cos_b
        lo, hi = lead * theta - span, lead * theta + span
        if not residual(lo) > 0.0 > residual(hi):
            raise Valve2dError(f"no rest state: at theta = {theta:g} rad the bridge cannot hold the "
                               f"spool (the centring spring k_a = {p.k_a:g} N/m outweighs the end forces)")
        x = brentq(residual, lo, hi, xtol=1e-18, rtol=1e-15, maxiter=200)
        p_c, jet = self.pressure_and_jet(lead * theta - x)
        return x, p_c, jet


def _rotor_angle(theta_m0: float, torque: float, T_m: float, Z: int, T_d: float) -> float:
    """theta_r with T_m sin(Z (theta_m0 - theta_r)) - T_d sin(4 Z theta_r) = torque, on the
    stable branch within half a tooth pitch of theta_m0 continued from T_d = 0."""
    if abs(torque) >= T_m:
        raise Valve2dError(f"no rest state: the coupling must carry {torque:g} N m, beyond the "
                           f"stepper's holding torque T_m = {T_m:g} N m")
    rotor = theta_m0 - math.asin(torque / T_m) / Z
    if T_d == 0.0:
        return rotor
    for k in range(1, 33):
        detent = T_d * k / 32
        for _ in range(50):
            f = T_m * math.sin(Z * (theta_m0 - rotor)) - detent * math.sin(4 * Z * rotor) - torque
            slope = -T_m * Z * math.cos(Z * (theta_m0 - rotor)) - 4 * Z * detent * math.cos(4 * Z * rotor)
            if not slope < 0.0:
                raise Valve2dError(f"no rest state: with the detent torque T_d = {T_d:g} N m the rotor "
                                   "has no stable rest connected to the null")
            step = f / slope
            rotor -= step
            if abs(step) < 1e-16:
                break
    if abs(Z * (theta_m0 - rotor)) >= math.pi:
        raise Valve2dError("no rest state: the rotor would rest more than half a tooth pitch from the field")
    return rotor
