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
