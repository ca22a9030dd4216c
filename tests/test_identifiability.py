"""The identifiability benchmark (benchmarks/identifiability.py) on a two-recording plan,
against two independent truths:

- the bridge's flow gain K_q = 2 C_d c(h0) sqrt(p_s/rho) (docs/physics.md 3): with the
  chamber pressure held near p_s/2 by the force balance, the spool's velocity is the net
  orifice flow over A_L, which only sees C_d sqrt(p_s); a lower supply pressure p_s' is
  therefore imitated by C_d' = C_d sqrt(p_s'/p_s), and the benchmark must find that value
  and call the pair inseparable;
- a delay cannot lose gain: over whole periods of a sine y, the delay's change
  y(t - tau) - y(t) ~ -tau y' is orthogonal to a gain's change (k - 1) y (the integral of
  y y' over a period is zero), so neither imitates the other: residual share near 1.
"""
from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import pytest

from valve2d.sim.campaign import PlannedRecording
from valve2d.sim.commands import Sine
from valve2d.sim.parameters import PAPER

BENCH = Path(__file__).resolve().parent.parent / "benchmarks" / "identifiability.py"
STROKE = PAPER.full_stroke
PLAN = [PlannedRecording("sine_a025_f080", Sine(0.25 * STROKE, 80.0), 0.15, "sine dwell 25 % 80 Hz"),
        PlannedRecording("sine_a050_f200", Sine(0.5 * STROKE, 200.0), 0.10, "sine dwell 50 % 200 Hz")]
# magnitudes (benchmarks/identifiability.py magnitudes()): p_s = p_s0 exp(-m), C_d = C_d0 exp(m),
# k_x = exp(m), tau_x = m [s]
TYPICAL = {"supply_pressure": 0.10, "recalibration:C_d": 0.05, "sensor_gain[x]": 0.02, "sensor_delay[x]": 5e-5}


@pytest.fixture(scope="module")
def measured():
    spec = importlib.util.spec_from_file_location("identifiability", BENCH)
    bench = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("identifiability", bench)
    spec.loader.exec_module(bench)
    return bench.measure(plan=PLAN, only=tuple(TYPICAL), typical=TYPICAL, discriminate_pairs=False,
                         log=lambda *_: None)


def test_a_lower_supply_pressure_is_a_lower_discharge_coefficient(measured):
    f = measured["fits"]["supply_pressure", "recalibration:C_d"]
    expected = PAPER.C_d * math.sqrt(math.exp(-TYPICAL["supply_pressure"]))     # C_d sqrt(p_s'/p_s)
    # within 2 % of the deviation the closed form predicts (a 5 % change of C_d)
    assert math.log(f.value / PAPER.C_d) == pytest.approx(math.log(expected / PAPER.C_d), rel=0.02)
    assert f.share < 0.02
    assert not f.separable
    back = measured["fits"]["recalibration:C_d", "supply_pressure"]
    assert back.value == pytest.approx(PAPER.p_s * math.exp(2 * TYPICAL["recalibration:C_d"]), rel=0.002)
    assert not back.separable


@pytest.mark.parametrize("a, b", [("sensor_gain[x]", "sensor_delay[x]"), ("sensor_delay[x]", "sensor_gain[x]")])
def test_a_sensor_gain_and_a_sensor_delay_are_separable(measured, a, b):
    f = measured["fits"][a, b]
    assert f.share > 0.95
    assert f.separable
    assert f.chi_square > 10 * f.need
