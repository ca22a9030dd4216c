"""hypotheses.py: the vocabulary is one table, scaled by the valve's own values."""
import pytest

from valve2d import PAPER
from valve2d.sim.diagnosis.hypotheses import TABLE, vocabulary
from valve2d.sim.diagnosis.replay import Spec
from valve2d.sim.effects import VOCABULARY, Effect


def test_every_effect_the_simulator_knows_is_a_hypothesis():
    keys = {h.name for h in vocabulary(PAPER)}
    assert set(VOCABULARY) <= keys
    assert {h.key for h in vocabulary(PAPER)} >= {f"recalibration:{n}" for n in ("J_g", "T_m", "B_r", "h0", "C_d")}


def test_an_effect_the_simulator_does_not_know_is_left_out():
    named = {e.name for e in TABLE}
    unknown = named - set(VOCABULARY)
    assert not unknown & {h.name for h in vocabulary(PAPER)}


def test_ranges_scale_with_the_valve_not_a_generator():
    a = {h.key: h.knob for h in vocabulary(PAPER)}
    b = {h.key: h.knob for h in vocabulary(PAPER.replace(T_m=2 * PAPER.T_m, T=2 * PAPER.T))}
    assert b["rotary_friction"].hi == pytest.approx(2 * a["rotary_friction"].hi)
    assert b["rotary_friction"].grid == pytest.approx(tuple(2 * g for g in a["rotary_friction"].grid))
    assert b["coil_lag"].hi == pytest.approx(2 * a["coil_lag"].hi)
    assert b["recalibration:T_m"].nominal == pytest.approx(2 * PAPER.T_m)


def test_apply_sets_one_parameter_and_keeps_the_others():
    hyps = {h.key: h for h in vocabulary(PAPER)}
    spec = hyps["sensor_delay[x]"].apply(Spec(PAPER), 1e-4)
    spec = hyps["sensor_delay[theta]"].apply(spec, 2e-4)
    assert spec.sensor_of("x")["tau"] == pytest.approx(1e-4) and spec.sensor_of("theta")["tau"] == pytest.approx(2e-4)
    spec = hyps["rotary_friction"].apply(spec, 0.01)
    assert spec.effects == (Effect("rotary_friction", {"T_f": 0.01}),)
    assert hyps["recalibration:J_g"].apply(Spec(PAPER), 2e-6).params.J_g == pytest.approx(2e-6)
    assert not hyps["sensor_gain[x]"].needs_simulation and hyps["load_torque"].needs_simulation


def test_only_restricts_the_vocabulary():
    keys = ("sensor_delay[x]", "rotary_friction")
    assert {h.key for h in vocabulary(PAPER, only=keys)} == set(keys)
