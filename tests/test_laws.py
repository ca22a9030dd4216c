"""The C laws agree with each other: the plugin's fused operating point equals the
separate laws it stands for (pressure, K_c, K_x by finite differences)."""
import ctypes

import numpy as np
import pytest

from valve2d.sim import laws
from valve2d.sim.native import library
from valve2d.sim.parameters import PAPER


def operating_point(p, e, v, leakage=0.0):
    kc, kx = ctypes.c_double(), ctypes.c_double()
    pc = library().v2d_bridge_operating_point(ctypes.byref(laws.bridge_params(p, leakage)), e, v,
                                              0.5 * p.p_s, ctypes.byref(kc), ctypes.byref(kx))
    return pc, kc.value, kx.value


@pytest.mark.parametrize("leakage", [0.0, 1e-13])
def test_fused_operating_point_matches_the_separate_laws(leakage):
    rng = np.random.default_rng(1)
    for _ in range(300):
        e = rng.uniform(-3e-4, 3e-4)
        v = rng.normal() * rng.choice([1e-4, 1e-2, 0.3])
        pc, kc, kx = operating_point(PAPER, e, v, leakage)
        pc_ref, kc_ref = laws.chamber_pressure(PAPER, e, v, leakage)
        assert pc == pytest.approx(pc_ref, rel=1e-6, abs=1e-3)
        assert kc == pytest.approx(kc_ref, rel=1e-6)
        # K_x = d(Q_A - Q_B)/de at fixed p_c, by central differences of the flow law
        de = 1e-9
        bp = laws.bridge_params(PAPER, 0.0)
        net = lambda ee: library().v2d_chamber_net_inflow(ctypes.byref(bp), ee, pc, None)  # noqa: E731
        fd = (net(e + de) - net(e - de)) / (2 * de)
        assert kx == pytest.approx(fd, rel=1e-4, abs=1e-12)


def test_flow_gain_at_the_null_is_K_q_cos_beta():
    _, _, kx = operating_point(PAPER, 0.0, 0.0)
    assert kx == pytest.approx(laws.null_flow_gain(PAPER) * np.cos(PAPER.beta), rel=1e-9)


# ---------------------------------------------------------------------------
# fidelity options (docs/physics.md 6.2): each C law against its closed form or limit,
# written here from the doc
# ---------------------------------------------------------------------------
import math  # noqa: E402

from oracle import segment_area, segment_chord  # noqa: E402

P = PAPER
K_ORIFICE = P.C_d * math.sqrt(2 / P.rho)


def perimeter(h, r):
    return 2 * r * math.acos(1 - h / r) + 2 * math.sqrt(2 * r * h - h * h)


def critical_pressure(h, Re_c, p=P):
    d_h = 4 * segment_area(h, p.r_d) / perimeter(h, p.r_d)
    return 0.5 * p.rho * (Re_c * (p.mu / p.rho) / (p.C_d * d_h)) ** 2


def test_crescent_perimeter_and_hydraulic_diameter():
    r = P.r_d
    for h in (1e-7, 1e-5, 3e-5, 1.1e-4, r, 1.9 * r):
        assert laws.crescent_perimeter(h, r) == pytest.approx(perimeter(h, r), rel=1e-12)
    assert laws.crescent_perimeter(2 * r, r) == pytest.approx(2 * math.pi * r, rel=1e-12)
    assert laws.crescent_perimeter(0.0, r) == 0.0
    h = 1e-4 * r      # a thin crescent: D_H = 4 A / P -> 4 h / 3
    assert 4 * laws.crescent_area(h, r) / laws.crescent_perimeter(h, r) == pytest.approx(4 * h / 3, rel=1e-3)


@pytest.mark.parametrize("Re_c", [12.0, 150.0])
@pytest.mark.parametrize("h", [3e-6, 3e-5, 1.1e-4, 1e-3])
def test_laminar_orifice_limits(h, Re_c):
    area, d_h = segment_area(h, P.r_d), 4 * segment_area(h, P.r_d) / perimeter(h, P.r_d)
    p_cr = critical_pressure(h, Re_c)
    # dp << p_cr: the linear law Q = 2 C_d^2 D_H A dp / (Re_c mu)
    dp = 1e-5 * p_cr
    linear = 2 * P.C_d**2 * d_h * area * dp / (Re_c * P.mu)
    assert laws.laminar_orifice_flow(P, h, dp, Re_c) == pytest.approx(linear, rel=1e-8)
    assert laws.laminar_orifice_flow(P, h, -dp, Re_c) == pytest.approx(-linear, rel=1e-8)
    # dp >> p_cr: the turbulent law of section 3
    dp = 1e5 * p_cr
    turbulent = K_ORIFICE * area * math.sqrt(dp)
    assert laws.laminar_orifice_flow(P, h, dp, Re_c) == pytest.approx(turbulent, rel=1e-9)
    # at dp = p_cr the transition formula itself: 2^(-1/4) of the turbulent flow
    assert laws.laminar_orifice_flow(P, h, p_cr, Re_c) == pytest.approx(
        K_ORIFICE * area * math.sqrt(p_cr) * 2 ** -0.25, rel=1e-12)


def test_laminar_transition_tends_to_the_turbulent_law_as_Re_c_vanishes():
    for Re_c in (1e-2, 1e-4, 1e-6):
        for e in (-1e-4, 0.0, 5e-5):
            for v in (0.0, 0.01):
                turbulent, _ = laws.chamber_pressure(P, e, v)
                laminar, _ = laws.chamber_pressure(P, e, v, Re_c=Re_c)
                assert laminar == pytest.approx(turbulent, rel=10 * Re_c**2 + 1e-9)


@pytest.mark.parametrize("Re_c", [12.0, 150.0])
def test_laminar_operating_point_derivatives(Re_c):
    """The plugin's Newton slope: K_c and K_x of the laminar bridge against finite differences
    of the net inflow (so the slide's implicit step converges quadratically)."""
    q = P.replace(h0=0.03e-3)
    bp = laws.bridge_params(q, 0.0, Re_c)
    rng = np.random.default_rng(3)
    for _ in range(100):
        e = rng.uniform(-6e-5, 6e-5)
        v = rng.normal() * 1e-2
        kc, kx = ctypes.c_double(), ctypes.c_double()
        pc = library().v2d_bridge_operating_point(ctypes.byref(bp), e, v, 0.5 * q.p_s, ctypes.byref(kc),
                                                  ctypes.byref(kx))
        net = lambda ee, pp: laws.chamber_net_inflow(q, ee, pp, Re_c=Re_c)  # noqa: E731
        assert net(e, pc) == pytest.approx(q.end_area * v, rel=1e-9, abs=1e-15)
        dp, de = 1e-3 * abs(pc) + 1.0, 1e-10
        assert kc.value == pytest.approx(-(net(e, pc + dp) - net(e, pc - dp)) / (2 * dp), rel=1e-5)
        assert kx.value == pytest.approx((net(e + de, pc) - net(e - de, pc)) / (2 * de), rel=1e-5)


def held_opening(e, p=P):
    """Spool still: Q_A = Q_B gives p_c = p_s A_A^2/(A_A^2 + A_B^2) (docs/physics.md 6.2)."""
    a_a = segment_area(p.h0 + e * math.cos(p.beta), p.r_d)
    a_b = segment_area(p.h0 - e * math.cos(p.beta), p.r_d)
    return a_a, a_b, p.p_s * a_a**2 / (a_a**2 + a_b**2)


@pytest.mark.parametrize("phi_j, k_f", [(1.2043, 1.0), (0.5, 2.0)])
def test_flow_force_at_a_held_opening(phi_j, k_f):
    for e in np.linspace(-1.5e-4, 1.5e-4, 13):
        a_a, a_b, p_c = held_opening(e)
        assert laws.chamber_pressure(P, e, 0.0)[0] == pytest.approx(p_c, rel=1e-9)
        net = k_f * 2 * P.C_d * math.cos(phi_j) * (a_a * abs(P.p_s - p_c) - a_b * abs(p_c))
        axial, torque = laws.flow_force(P, e, p_c, phi_j, k_f)
        assert axial == pytest.approx(math.cos(P.beta) * net, rel=1e-12, abs=1e-15)
        assert torque == pytest.approx(-P.R * math.sin(P.beta) * net, rel=1e-12, abs=1e-18)
    # at the null the jets cancel
    assert laws.flow_force(P, 0.0, 0.5 * P.p_s) == (0.0, 0.0)


def test_flow_force_stiffness_at_the_null():
    """With p_c held at p_s/2 (the force balance holds it there in motion) the torque is a
    stiffness on e: -R sin(beta) cos(beta) k_f 2 C_d c(h0) p_s cos(phi_j) (docs/physics.md 6.2).
    At a held opening p_c follows e instead and the net force reverses its sign."""
    phi_j = 1.2043
    stiffness = -P.R * math.sin(P.beta) * math.cos(P.beta) * 2 * P.C_d * segment_chord(P.h0, P.r_d) * P.p_s \
        * math.cos(phi_j)
    de = 1e-8
    moving = (laws.flow_force(P, de, 0.5 * P.p_s)[1] - laws.flow_force(P, -de, 0.5 * P.p_s)[1]) / (2 * de)
    assert moving == pytest.approx(stiffness, rel=1e-6)
    held = (laws.flow_force(P, de, held_opening(de)[2])[1]
            - laws.flow_force(P, -de, held_opening(-de)[2])[1]) / (2 * de)
    assert held == pytest.approx(-stiffness, rel=1e-4)


def test_jet_force_partial_derivatives():
    bp = laws.bridge_params(P, jet_coef=laws.jet_coefficient(P, 1.2043, 1.0))
    jet = lambda e, p: library().v2d_jet_force(ctypes.byref(bp), e, p, None, None)  # noqa: E731
    for e in (-2e-4, -3e-5, 0.0, 4e-5, 2e-4):
        for p_c in (-2e5, 3e6, 0.5 * P.p_s, 2.2e7):
            d_de, d_dp = ctypes.c_double(), ctypes.c_double()
            library().v2d_jet_force(ctypes.byref(bp), e, p_c, ctypes.byref(d_de), ctypes.byref(d_dp))
            assert d_de.value == pytest.approx((jet(e + 1e-10, p_c) - jet(e - 1e-10, p_c)) / 2e-10, rel=1e-5, abs=1e-6)
            assert d_dp.value == pytest.approx((jet(e, p_c + 10.0) - jet(e, p_c - 10.0)) / 20.0, rel=1e-6, abs=1e-15)


def stribeck(T_s, T_f, w_s, w):
    """docs/physics.md 6.2 (Simscape Rotational Friction without its viscous part)."""
    u = w / w_s
    return -(math.sqrt(2 * math.e) * (T_s - T_f) * math.exp(-u * u) * u + T_f * math.tanh(10 * math.sqrt(2) * u))


@pytest.mark.parametrize("T_s, T_f, w_s", [(7.5e-3, 5e-3, 0.1), (0.02, 0.002, 1e-3), (5e-3, 5e-3, 3.0)])
def test_breakaway_friction_law(T_s, T_f, w_s):
    for w in np.concatenate([-np.logspace(-6, 2, 20) * w_s, [0.0], np.logspace(-6, 2, 20) * w_s]):
        torque, slope = laws.breakaway_friction(T_s, T_f, w_s, w)
        assert torque == pytest.approx(stribeck(T_s, T_f, w_s, w), rel=1e-12, abs=1e-18)
        dw = 1e-7 * w_s
        fd = -(stribeck(T_s, T_f, w_s, w + dw) - stribeck(T_s, T_f, w_s, w - dw)) / (2 * dw)
        assert slope == pytest.approx(fd, rel=1e-5, abs=1e-6 * T_s / w_s)
    # peaks at T_s (to 1e-4) near w_s/sqrt(2), falls to T_f above a few w_s
    w = np.linspace(0.3, 1.5, 20001) * w_s
    peak = max(-laws.breakaway_friction(T_s, T_f, w_s, v)[0] for v in w)
    assert peak == pytest.approx(T_s, rel=1e-4)
    assert -laws.breakaway_friction(T_s, T_f, w_s, 5 * w_s)[0] == pytest.approx(T_f, rel=1e-8)   # exp(-25) left
    assert laws.breakaway_friction(T_s, T_f, w_s, 0.0)[0] == 0.0


def test_dead_zone():
    assert [laws.dead_zone(phi, 0.01) for phi in (-0.03, -0.01, 0.0, 0.004, 0.01, 0.025)] == \
        pytest.approx([-0.02, 0.0, 0.0, 0.0, 0.0, 0.015], abs=1e-15)
    assert laws.dead_zone(0.3, 0.0) == 0.3


def test_clearance_geometry_annulus_and_couette():
    """Merritt 4-5 and Couette shear; the doc's numbers for spool 3 and l_land = 5 mm."""
    l_land = 5e-3
    G, b_x, B_s = laws.clearance_geometry(P, l_land)
    assert G == pytest.approx(math.pi * 2 * P.R * P.delta**3 / (12 * P.mu * l_land), rel=1e-12)
    assert b_x == pytest.approx(P.mu * math.pi * 2 * P.R * l_land / P.delta, rel=1e-12)
    assert B_s == pytest.approx(b_x * P.R**2, rel=1e-12)
    assert (G, b_x, B_s) == pytest.approx((3.0e-15, 1.04, 3.7e-5), rel=0.02)
    assert B_s / P.B_r == pytest.approx(0.014, rel=0.05)


def test_phase_currents_exact_over_a_step():
    from scipy.integrate import quad

    tau, h = 2e-4, 25e-6
    cmd, emf, now = (0.3, -0.8), (120.0, -40.0), (1.0, 0.1)
    nxt, mean = laws.phase_currents(tau, h, cmd, emf, now)
    for k in range(2):
        sol = lambda s, k=k: cmd[k] + tau * emf[k] + (now[k] - cmd[k] - tau * emf[k]) * math.exp(-s / tau)  # noqa: E731
        assert nxt[k] == pytest.approx(sol(h), rel=1e-13)
        assert mean[k] == pytest.approx(quad(sol, 0, h, epsabs=0, epsrel=1e-13)[0] / h, rel=1e-12)
    # ideal drive: the currents are the command
    assert laws.phase_currents(0.0, h, cmd, emf, now) == (cmd, cmd)


def test_back_emf_drive():
    emf_gain, Z = 3.0, 50
    for theta_r, w in ((0.0, 2.0), (0.01, -5.0), (0.3, 1.0)):
        g = laws.back_emf(emf_gain, Z, theta_r, w)
        assert g == pytest.approx((emf_gain * w * math.sin(Z * theta_r), -emf_gain * w * math.cos(Z * theta_r)),
                                  rel=1e-14, abs=1e-14)


def test_cavitating_pressure_complementarity():
    h, p_v = 25e-6, -1e5
    for e, v, cavity in ((0.0, 0.0, 0.0), (-1e-4, 0.05, 0.0), (-2.5e-4, 0.8, 0.0), (-2.5e-4, 0.8, 1e-9),
                         (-2.5e-4, -0.2, 3e-9)):
        pc, nxt = laws.cavitating_pressure(P, e, v, cavity, h, p_v)
        # the continuity root for the demand A_L v + V_cav/h, clamped
        free, _ = laws.chamber_pressure(P, e, v + cavity / (h * P.end_area))
        if free >= p_v:
            assert pc == pytest.approx(free, rel=1e-12) and nxt == 0.0
        else:
            assert pc == p_v
            expected = cavity + h * (P.end_area * v - laws.chamber_net_inflow(P, e, p_v))
            assert nxt == pytest.approx(expected, rel=1e-9) and nxt > 0.0


def test_dead_zone_kink_correction_is_the_exact_hat_mean_over_the_step_window():
    """<dz(phi0 + s dphi)> over s in [-1, 1] with the hat weight 1 - |s|, minus dz(phi0)
    (quadrature here); zero on a step that crosses no edge of the play."""
    from scipy.integrate import quad

    a = 0.01
    for phi0, dphi in ((0.0099, 4e-4), (0.0101, -4e-4), (-0.0102, 6e-4), (0.0, 0.03), (0.005, 1e-3),
                       (0.02, -1e-3), (0.0099, -4e-4)):
        kinks = sorted({0.0, *[(k * a - phi0) / dphi for k in (-1, 1) if abs((k * a - phi0) / dphi) < 1.0]})
        mean = quad(lambda s: (1 - abs(s)) * laws.dead_zone(phi0 + s * dphi, a), -1.0, 1.0, points=kinks,
                    epsabs=1e-15, epsrel=1e-12)[0]
        expected = mean - laws.dead_zone(phi0, a)
        got = library().v2d_dead_zone_hat_correction(phi0, dphi, a)
        assert got == pytest.approx(expected, rel=1e-9, abs=1e-16)
    assert library().v2d_dead_zone_hat_correction(0.005, 1e-3, a) == 0.0      # inside, no edge
    assert library().v2d_dead_zone_hat_correction(0.02, -1e-3, a) == 0.0      # engaged, no edge


@pytest.mark.parametrize("law", ["coulomb", "breakaway"])
def test_friction_work_is_the_antiderivative_of_the_torque(law):
    """W(w) = integral of T (the frictions' work per angle, docs/physics.md 8): its central
    difference is the torque law, and W(w1) - W(w0) its quadrature."""
    from scipy.integrate import quad

    lib = library()
    if law == "coulomb":
        F, scale = 0.016, 0.01
        work = lambda w: lib.v2d_coulomb_work(F, w, scale)  # noqa: E731
        torque = lambda w: lib.v2d_coulomb(F, w, scale, None)  # noqa: E731
    else:
        T_s, T_f, w_s = 7.5e-3, 5e-3, 0.1
        work = lambda w: lib.v2d_breakaway_friction_work(T_s, T_f, w_s, w)  # noqa: E731
        torque = lambda w: laws.breakaway_friction(T_s, T_f, w_s, w)[0]  # noqa: E731
    for w in (-3.0, -0.05, -0.004, 0.0, 0.002, 0.03, 0.4, 12.0):
        d = 1e-7
        assert (work(w + d) - work(w - d)) / (2 * d) == pytest.approx(torque(w), rel=1e-6, abs=1e-10)
    for w0, w1 in ((-0.5, 0.3), (0.001, 0.02), (2.0, -2.0)):
        expected = quad(torque, w0, w1, points=[0.0] if w0 * w1 < 0 else None, epsabs=1e-15, epsrel=1e-12)[0]
        assert work(w1) - work(w0) == pytest.approx(expected, rel=1e-9, abs=1e-15)
