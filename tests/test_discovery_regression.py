"""The sparse regression of the discovery (regression.py) and the port ranking (ports.py)
on constructed problems with known answers."""
import numpy as np
import pytest

from valve2d.sim.discovery.periodic import _pair_fit
from valve2d.sim.discovery.ports import rank_ports
from valve2d.sim.discovery.regression import least_squares, stlsq


def _problem(seed=0, n=2000, m=12, noise=0.02):
    rng = np.random.default_rng(seed)
    psi = rng.normal(size=(n, m)) * rng.uniform(0.1, 10.0, size=m)     # columns of any scale
    psi[:, 5] = psi[:, 4] + 0.05 * rng.normal(size=n) * np.linalg.norm(psi[:, 4]) / np.sqrt(n)  # near-collinear
    c = np.zeros(m)
    c[2], c[7], c[8] = 0.7, -1.3, 0.4          # 7 and 8: one group (a harmonic's sine and cosine)
    r0 = -(psi @ c) + noise * rng.normal(size=n) * np.linalg.norm(psi @ c) / np.sqrt(n)
    groups = [f"g{k}" for k in range(m)]
    groups[8] = "g7"
    return psi, r0, groups, c


def test_stlsq_finds_the_sparse_groups_and_least_squares_their_coefficients():
    psi, r0, groups, c = _problem()
    active = stlsq(psi, r0, groups, max_groups=3)
    assert set(active) == {"g2", "g7"} and sorted(active["g7"]) == [7, 8]
    cols = sorted(k for g in active for k in active[g])
    coef, share = least_squares(psi, r0, cols)
    assert coef == pytest.approx(c[cols], rel=0.02)
    assert share > 0.99


def test_stlsq_keeps_at_most_max_groups_and_nothing_from_noise():
    psi, r0, groups, _ = _problem(seed=1)
    assert len(stlsq(psi, r0, groups, max_groups=1)) == 1
    rng = np.random.default_rng(3)
    assert stlsq(psi, rng.normal(size=len(r0)), groups) == {}     # a residual none of the columns explain


def test_pair_fit_free_and_on_the_circle():
    rng = np.random.default_rng(2)
    ps, pc = rng.normal(size=500), rng.normal(size=500)
    a, b = 0.6, -0.8
    r = -(a * ps + b * pc)
    assert _pair_fit(r, ps, pc) == pytest.approx([a, b], rel=1e-9)
    ab = _pair_fit(r, ps, pc, amplitude=1.0)                         # |(a, b)| = 1: the phase alone
    assert ab == pytest.approx([a, b], abs=1e-4)


def test_ports_rank_by_reach_and_balance():
    x_only = rank_ports({("x", "digital"): 0.7, ("x", "valve"): 0.3})
    order = [p["port"] for p in x_only]
    assert set(order[:3]) == {"slide_force", "chamber_flow", "sensor_x"}
    assert {p["port"]: p["score"] for p in x_only}["spool_torque"] == 0.0
    theta_only = {p["port"]: p["score"] for p in rank_ports({("theta", "digital"): 1.0})}
    assert theta_only["sensor_theta"] == 1.0 and theta_only["rotor_torque"] == 0.0
    both = {p["port"]: p for p in rank_ports({("theta", "digital"): 0.5, ("x", "digital"): 0.4,
                                               ("x", "valve"): 0.1})}
    assert both["spool_torque"]["score"] == pytest.approx(0.9)
    assert "cannot act on x on valve recordings" in both["spool_torque"]["why"]
