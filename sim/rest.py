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

Discovered terms that act in the plugin (docs/physics.md 12) count like effects: their
ports, evaluated by the C evaluator of valve_discrepancy.c at the still valve (every
velocity zero, t = 0, the phase currents at the rest phasor), join the balances above
(a torque on the rotor or the spool, a coupling torque, a force on the slide, a flow into
the chamber inside continuity) and the same fixed point is iterated.
"""
from __future__ import annotations

import ctypes
import math
import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from . import laws
from .errors import Valve2dError
from .model import PhysicsSetup
from .native import DiscrepancyInput, DiscrepancyOutput, library

_THETA_TOL_RAD = 1e-15
_NULL_SHIFTING = ("T_L", "G_l")   # numerics whose non-zero value moves the rest off the null
_SOLVED: OrderedDict = OrderedDict()   # rest states solved, by everything they depend on (rest_state)
_SOLVED_MAX = 4096
_SOLVED_LOCK = threading.Lock()   # simulate_batch may run on several threads


@dataclass(frozen=True)
class RestState:
    """The valve at rest (docs/physics.md 7)."""

    field_angle: float        # theta_m0 [rad]
    rotor_angle: float        # theta_r [rad]
    spool_angle: float        # theta [rad] (imposed on the valve experiment)
    x: float                  # [m]
    chamber_pressure: float   # p_c [Pa]
    currents: tuple[float, float]   # normalised phase currents (cos Z theta_m0, sin Z theta_m0)


def rest_state(setup: PhysicsSetup, experiment: str = "digital", rest_command: float = 0.0,
               discrepancy=None) -> RestState:
    """The static equilibrium of section 7 for the valve of `setup` with the field (digital)
    or the imposed spool angle (valve) at `rest_command` [rad]; `discrepancy` is the table of
    discovered plugin terms (model.discrepancy_table), or None."""
    acts = _acts_at_rest(discrepancy)
    p, n = setup.params, setup.numerics
    if rest_command == 0.0 and not acts and not any(n[k] != 0.0 for k in _NULL_SHIFTING):
        # every other law vanishes at the null (the jets cancel, the holes' flows balance at
        # p_s/2, frictions and detent are zero at rest): the null is the equilibrium exactly
        return RestState(0.0, 0.0, 0.0, 0.0, 0.5 * p.p_s, (1.0, 0.0))
    # a fit or a discovery stage asks again for the valve it asked about on the other recordings
    # (the rest is the same for every recording with the same rest command): solved once
    key = (p, tuple(sorted(n.items())), setup.backlash, experiment, float(rest_command),
           np.asarray(discrepancy, dtype=float).tobytes() if acts else None)
    with _SOLVED_LOCK:
        hit = _SOLVED.get(key)
        if hit is not None:
            _SOLVED.move_to_end(key)
            return hit
    ports = _Ports(setup, discrepancy, rest_command) if acts else None
    hit = _solve(setup, experiment, rest_command, ports)
    with _SOLVED_LOCK:
        _SOLVED[key] = hit
        while len(_SOLVED) > _SOLVED_MAX:
            _SOLVED.popitem(last=False)
    return hit


def _solve(setup: PhysicsSetup, experiment: str, rest_command: float, ports) -> RestState:
    """The nested root searches of the module docstring (rest_state, which keeps them)."""
    p, n = setup.params, setup.numerics
    bridge = _StaticBridge(setup, ports)
    if experiment == "valve":
        x, p_c, _ = bridge.slide(rest_command, 0.0)
        return RestState(0.0, 0.0, rest_command, x, p_c, (1.0, 0.0))
    theta_m0 = rest_command
    theta, rotor = theta_m0, theta_m0
    for _ in range(100):
        x, p_c, jet = bridge.slide(theta, rotor)
        coupling = n["T_L"] + p.R * math.sin(p.beta) * jet        # T_c = T_L - T_flow,theta
        spring = rotor_load = coupling
        if ports is not None:   # discovered torques (plugin: spool gets spool + coupling, rotor rotor - coupling)
            q = ports.at(theta, rotor, x, p_c)
            spring = coupling - q[1] - q[4]          # what the coupling's spring must carry
            rotor_load = coupling - q[1] - q[0]      # what the stepper must hold
        rotor = _rotor_angle(theta_m0, rotor_load, p.T_m, p.Z, n["T_d"])
        twist = spring / p.k_t
        if spring != 0.0:
            twist += math.copysign(0.5 * setup.backlash, spring)
        new = rotor - twist
        if abs(new - theta) <= _THETA_TOL_RAD * (1.0 if ports is None else 1e3):
            theta = new
            break
        theta = new
    else:
        raise Valve2dError("no rest state: the static equilibrium of docs/physics.md section 7 "
                           "did not converge")
    x, p_c, _ = bridge.slide(theta, rotor)
    za = p.Z * theta_m0
    return RestState(theta_m0, rotor, theta, x, p_c, (math.cos(za), math.sin(za)))


def _acts_at_rest(table) -> bool:
    """Whether a table of discovered plugin terms can exert anything on the still valve: not
    when every term is a function vanishing at 0 (every kind but the periodic one) of a
    velocity (theta', theta_r', the twist rate, x'), which is 0 at rest; then the valve rests
    where it rests without them, and the nested root searches with the C evaluator are spared."""
    if table is None or table[0] < 0.5:
        return False
    from .discovery.terms import KINDS, VARIABLES

    rates = {VARIABLES[v].code for v in ("theta_dot", "rotor_dot", "twist_dot", "x_dot")}
    periodic = KINDS["sine"].code
    rows = np.asarray(table[1:1 + 6 * int(round(table[0]))], dtype=float).reshape(-1, 6)
    return not all(int(k) != periodic and int(v) in rates for _, k, v, *_ in rows)


class _StaticBridge:
    """Continuity at rest (x' = 0) and the slide's static balance, from the C laws."""

    def __init__(self, setup: PhysicsSetup, ports=None):
        self.p, n = setup.params, setup.numerics
        self.leak, self.Re_c, self.jet = n["G_l"], n["Re_c"], n["jet_coef"]
        self.bp = laws.bridge_params(self.p, self.leak, self.Re_c, self.jet)
        self.ports = ports
        if ports is not None:       # laws.chamber_net_inflow's struct, built once for the root search
            self.bp_flow = laws.bridge_params(self.p, self.leak, self.Re_c)

    def pressure_and_jet(self, e: float, theta: float = 0.0, rotor: float = 0.0,
                         x: float = 0.0) -> tuple[float, float]:
        if self.ports is None:
            p_c, _ = laws.chamber_pressure(self.p, e, 0.0, self.leak, self.Re_c)
        else:   # continuity with the discovered chamber flow: Q_A - Q_B - Q_leak + Q_port(p_c) = 0
            def net(pc):
                return (laws.chamber_net_inflow(self.p, e, pc, bridge=self.bp_flow)
                        + self.ports.at(theta, rotor, x, pc)[3])
            lo, hi, span = 0.0, self.p.p_s, self.p.p_s
            while net(lo) < 0.0 and span < 1e3 * self.p.p_s:
                lo -= span
                span *= 2.0
            span = self.p.p_s
            while net(hi) > 0.0 and span < 1e3 * self.p.p_s:
                hi += span
                span *= 2.0
            if not net(lo) >= 0.0 >= net(hi):
                raise Valve2dError("no rest state: continuity has no root with the discovered chamber flow")
            from scipy.optimize import brentq  # here, not at the top: scipy.optimize costs 0.5 s of start-up
            p_c = brentq(net, lo, hi, xtol=1e-9, rtol=1e-15, maxiter=200)
        jet = laws.library().v2d_jet_force(ctypes.byref(self.bp), e, p_c, None, None) if self.jet else 0.0
        return p_c, jet

    def slide(self, theta: float, rotor: float = 0.0) -> tuple[float, float, float]:
        """(x, p_c, F_A - F_B) at rest for the spool angle theta (rotor: for discovered terms)."""
        p = self.p
        lead, cos_b = p.screw_lead, math.cos(p.beta)

        def residual(x):
            p_c, jet = self.pressure_and_jet(lead * theta - x, theta, rotor, x)
            f = p.end_area * p_c - 0.5 * p.end_area * p.p_s - p.k_a * x + cos_b * jet
            if self.ports is not None:
                f += self.ports.at(theta, rotor, x, p_c)[2]
            return f

        # the root lies where the holes can still move the balance: between hole A fully open
        # (h_A = 2 r_d, B shut) and hole B fully open; usually both are open (|e| cos(beta) < h0),
        # but a large leak rests the spool with B shut
        span = (2.0 * p.r_d - p.h0) / cos_b
        lo, hi = lead * theta - span, lead * theta + span
        if not residual(lo) > 0.0 > residual(hi):
            raise Valve2dError(f"no rest state: at theta = {theta:g} rad the bridge cannot hold the spool "
                               f"even with one hole fully open (chamber leak G_l = {self.leak:g} m^3/(s Pa), "
                               f"centring spring k_a = {p.k_a:g} N/m)")
        from scipy.optimize import brentq  # here: a run at the null never needs it (start-up)
        x = brentq(residual, lo, hi, xtol=1e-18, rtol=1e-15, maxiter=200)
        p_c, jet = self.pressure_and_jet(lead * theta - x, theta, rotor, x)
        return x, p_c, jet


class _Ports:
    """Discovered plugin terms at the still valve: the C evaluator of valve_discrepancy.c with
    every velocity zero, t = 0 and the phase currents at the rest phasor."""

    def __init__(self, setup: PhysicsSetup, table, theta_m0: float):
        p = setup.params
        self.table = np.ascontiguousarray(table, dtype=float)
        za = p.Z * theta_m0
        self.inp = DiscrepancyInput(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, theta_m0, math.cos(za), math.sin(za), 0.0,
                                    p.screw_lead, math.cos(p.beta), p.h0, p.r_d, int(p.Z))
        self.out = DiscrepancyOutput()
        self.fn = library().v2d_discrepancy_eval
        self.args = (self.table.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), len(self.table),
                     ctypes.byref(self.inp), ctypes.byref(self.out))

    def at(self, theta: float, rotor: float, x: float, p_c: float):
        """The five port outputs (rotor, spool, slide, chamber, coupling) at this still state."""
        self.inp.theta, self.inp.rotor, self.inp.x, self.inp.pressure = theta, rotor, x, p_c
        if self.fn(*self.args) < 0:
            raise Valve2dError("the table of discovered terms is malformed")
        return tuple(self.out.port)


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
