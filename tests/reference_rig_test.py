"""The rig benchmark's recordings and scorer (benchmarks/blind/rig_recordings.py,
score_rig.py): what they add is what they say, and the scorer reads partial diagnoses."""
import math
import sys
from pathlib import Path

import numpy as np
import pytest

BLIND = Path(__file__).resolve().parent.parent / "benchmarks" / "blind"
sys.path.insert(0, str(BLIND / "reference"))
sys.path.insert(0, str(BLIND))
import rig_recordings as rig  # noqa: E402
import score_rig  # noqa: E402

STROKE = 8 * 0.015708


@pytest.mark.parametrize("kind", rig.NOISE_KINDS)
def test_coloured_noise_has_its_sigma_and_is_not_white(kind):
    rng = np.random.default_rng(3)
    params = {"pink": {"f_low": 2.0}, "white+pink": {"f_low": 2.0}, "lowpass": {"f_c": 1000.0},
              "ar1": {"rho": 0.9}}[kind]
    y = rig.coloured_noise(rng, 20000, kind, 2e-4, 20000.0, params)
    assert np.std(y) == pytest.approx(2e-4, rel=1e-9)
    # white noise has a lag-1 autocorrelation near 0; every rig noise is coloured
    assert np.corrcoef(y[:-1], y[1:])[0, 1] > 0.2


def test_nuisances_are_offsets_hum_noise_and_quantisation():
    rng = np.random.default_rng(5)
    fs = {"theta": STROKE, "x": 7.75e-4}
    set_nuisances = rig.draw_set_nuisances(rng, fs)
    t = np.arange(0, 0.2, 1e-4)
    clean = {"theta": 0.02 * np.sin(2 * np.pi * 30 * t), "x": 1e-4 * np.sin(2 * np.pi * 30 * t)}
    recorded, added = rig.apply_nuisances(rng, t, clean, 1e4, set_nuisances)
    for sig in clean:
        q = added[sig]["quantization_step"]
        assert np.allclose(recorded[sig] / q, np.round(recorded[sig] / q))
        resid = recorded[sig] - clean[sig] - added[sig]["offset"]
        hum = sum(h["amplitude"] * np.sin(2 * np.pi * h["frequency_hz"] * t + h["phase"]) for h in added[sig]["hum"])
        rest = resid - hum
        assert np.std(rest) == pytest.approx(math.hypot(added[sig]["noise_rms"], q / math.sqrt(12)), rel=0.05)
        f = added[sig]["hum"][0]["frequency_hz"]
        assert min(abs(f - 50), abs(f - 60)) <= 0.06


def test_sample_times_with_jitter_are_increasing_and_irregular():
    rng = np.random.default_rng(1)
    t = rig.sample_times(rng, 0.1, 12800.0, 0.1)
    assert t[0] == 0.0 and t[-1] <= 0.1 and np.all(np.diff(t) > 0)
    assert np.std(np.diff(t)) > 0.05 / 12800.0
    regular = rig.sample_times(rng, 0.1, 44100.0, 0.0)
    assert np.allclose(np.diff(regular), 1 / 44100.0)


def test_recording_sets_mix_shapes_rates_and_experiments():
    rng = np.random.default_rng(11)
    recs = rig.draw_recording_set(rng, STROKE, 16, with_valve=True)
    assert len(recs) == 16 and [r.name for r in recs] == [f"run_{i:02d}" for i in range(1, 17)]
    assert {r.experiment for r in recs} == {"digital", "valve"}
    assert len({r.shape for r in recs}) >= 6
    for r in recs:
        u = r.signal(np.linspace(0, r.duration, 2000))
        assert np.max(np.abs(u)) <= 0.95 * STROKE + 1e-12


TRUTH_OOV = {"category": "oov", "items": {"oov:quadratic_drag": {}},
             "oov": [{"term": "quadratic_drag", "port": "spool_rotation"}]}
TRUTH_ONE = {"category": "one", "concealable": True,
             "items": {"rotary_friction": {"T_f": {"true": 0.004, "off": 0.0, "scale": "linear"}}}}


def test_scorer_reads_partial_diagnoses():
    # nothing but a verdict
    assert score_rig.score_case({"category": "none", "items": {}}, {"verdict": "no_mismatch"})["correct"]
    s = score_rig.score_case(TRUTH_ONE, {"verdict": "explained",
                                         "explanation": [{"effect": "rotary_friction", "params": {"T_f": 0.0042},
                                                          "interval95": {"T_f": [0.0038, 0.0045]}}]})
    assert s["correct"] and s["param_errors"]["rotary_friction.T_f"] == pytest.approx(0.05)
    assert s["covered"]["rotary_friction.T_f"]
    assert not score_rig.score_case(TRUTH_ONE, {"verdict": "explained", "recalibrated": {"B_r": 3e-3}})["correct"]
    # out of vocabulary: a vocabulary story with nothing remaining is wrong, a partial one right
    as_vocab = score_rig.score_case(TRUTH_OOV, {"verdict": "explained",
                                                "explanation": [{"effect": "rotary_friction", "params": {}}]})
    assert as_vocab["oov_as_vocabulary"] and not as_vocab["correct"]
    partial = score_rig.score_case(TRUTH_OOV, {"verdict": "explained", "remaining": [{"signal": "theta"}],
                                               "explanation": [{"effect": "rotary_friction", "params": {}}]})
    assert partial["correct"]
    found = score_rig.score_case(TRUTH_OOV, {"verdict": "explained", "explanation": [
        {"effect": "torque on the spool rotation", "discovered": True, "port": "spool rotation",
         "term": "-c*theta'*|theta'| (quadratic)",
         "fit": {"heldout_nrmse_before": 0.02, "heldout_nrmse_after": 0.01}}]})
    assert found["correct"] and found["discovery"] == [{"port": True, "shape": True, "improved_heldout": True}]
    assert score_rig.score_case(TRUTH_OOV, None)["verdict"] == "failed"
