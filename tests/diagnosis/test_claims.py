"""What the diagnosis claims once a hypothesis has passed the selection rule
(sim/diagnosis/engine.py): an effect whose 95 % interval holds its no-effect value
is not claimed; a recalibration whose interval holds the nominal value neither; nor
an effect that changes the set by less than a mismatch (its size against the
closed form of a delayed sine)."""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from valve2d import PAPER, Effect
from valve2d.sim.diagnosis.engine import _effect_size, _null_inside
from valve2d.sim.diagnosis.hypotheses import vocabulary
from valve2d.sim.diagnosis.noise import band_limit
from valve2d.sim.diagnosis.replay import Spec

HYPS = {h.key: h for h in vocabulary(PAPER)}


def _fit(hyp, lo, hi):
    return SimpleNamespace(hypotheses=(hyp,), interval95=((lo, hi),))


@pytest.mark.parametrize("key, lo, hi, inside", [
    ("sensor_delay[theta]", -3e-8, 1.2e-5, True),     # a delay not told from none
    ("sensor_delay[theta]", 5e-7, 1.1e-5, False),
    ("load_torque", -1e-3, 4e-3, True),               # a signed knob: 0 is no effect
    ("load_torque", 1e-3, 4e-3, False),
    ("sensor_gain[x]", 0.99, 1.02, True),             # a gain: 1 is no effect
    ("sensor_gain[x]", 1.01, 1.02, False),
    ("recalibration:C_d", 0.60, 0.62, True),          # the nominal value inside
    ("recalibration:C_d", 0.66, 0.68, False),
    ("rotary_friction", 1e-6, 1e-2, False),           # a log knob has no zero to hold
])
def test_no_effect_inside_the_interval(key, lo, hi, inside):
    hyp = HYPS[key]
    words = _null_inside(_fit(hyp, lo, hi), hyp)
    assert (words is not None) is inside
    if inside:
        assert hyp.knob.name in words


def test_only_the_hypothesis_asked_about_is_read():
    a, b = HYPS["recalibration:C_d"], HYPS["sensor_delay[theta]"]
    fit = SimpleNamespace(hypotheses=(a, b), interval95=((0.66, 0.68), (-1e-7, 1e-5)))
    assert _null_inside(fit, a) is None
    assert _null_inside(fit, b) is not None


class _DelayReplayer:
    """Predicts x = A sin(2 pi f (t - tau)) for a spec carrying sensor_delay[x], tau = 0 otherwise."""

    def __init__(self, f, amp):
        self.f, self.amp = f, amp

    def predict(self, specs, indices, dt):
        out = []
        t = np.arange(0.0, 0.2, 1e-5)
        for spec in specs:
            tau = next((e.params["tau_x"] for e in spec.all_effects() if e.name == "sensor_delay"), 0.0)
            x = self.amp * np.sin(2 * math.pi * self.f * (t - tau))
            out.append([SimpleNamespace(t=t, x=x, theta=np.zeros_like(t)) for _ in indices])
        return out


def _target(fs, f, amp):
    t = np.arange(0.0, 0.2, 1.0 / fs)
    return SimpleNamespace(t=t, signals=("x",), rms={"x": amp / math.sqrt(2)}, band=band_limit(fs, PAPER.T),
                           to_grid=lambda v: v, info=SimpleNamespace(label=f"sine {f:g} Hz"))


@pytest.mark.parametrize("f, tau", [(200.0, 3e-6), (250.0, 2e-5)])
def test_effect_size_of_a_delay_is_the_closed_form(f, tau):
    """x(t) - x(t - tau) for a sine of amplitude A is 2 A sin(pi f tau) cos(...): its RMS over the
    signal's RMS is 2 sin(pi f tau); the same on every recording, so pooled and single agree."""
    hyp = HYPS["sensor_delay[x]"]
    ctx = SimpleNamespace(replayer=_DelayReplayer(f, 1e-4), targets=[_target(10000.0, f, 1e-4)] * 3)
    spec = Spec(PAPER).with_effect(Effect("sensor_delay", {"tau_x": tau}))
    fit = SimpleNamespace(hypotheses=(hyp,), values=(tau,), spec=spec)
    pooled, single, where = _effect_size(ctx, Spec(PAPER), fit, hyp, [0, 1, 2], 5e-5)
    expected = 2 * math.sin(math.pi * f * tau)
    assert pooled == pytest.approx(expected, rel=0.03)
    assert single == pytest.approx(expected, rel=0.03)
    assert f"{f:g} Hz" in where


# ------------------------------------------------------------------ Cochran's Q (fit.cochran_q)
def test_cochran_q_of_two_estimates_is_their_standardised_difference():
    from valve2d.sim.diagnosis.fit import cochran_q

    q, dof, p = cochran_q([1.0, 1.3], [1.96 * 0.1, 1.96 * 0.2])
    assert dof == 1
    assert q == pytest.approx(0.3**2 / (0.1**2 + 0.2**2))
    assert p == pytest.approx(math.erfc(math.sqrt(q / 2)))      # chi-square(1) tail = 2 (1 - Phi(sqrt q))
    assert cochran_q([0.5, 0.5, 0.5], [0.1, 0.2, 0.3])[0] == pytest.approx(0.0)


def test_cochran_q_holds_its_size_on_agreeing_estimates():
    """Estimates drawn about one value with their stated spreads: the test rejects at its
    nominal rate (0.1 % and 5 %, within binomial scatter of 20000 draws)."""
    from valve2d.sim.diagnosis.fit import CONSISTENCY_P, cochran_q

    rng = np.random.default_rng(7)
    s = np.array([0.02, 0.05, 0.1, 0.03, 0.3, 0.07])
    ps = np.array([cochran_q(0.4 + s * rng.standard_normal(len(s)), 1.96 * s)[2] for _ in range(20000)])
    assert abs(np.mean(ps < 0.05) - 0.05) < 4 * math.sqrt(0.05 * 0.95 / 20000)
    assert np.mean(ps < CONSISTENCY_P) < CONSISTENCY_P + 4 * math.sqrt(CONSISTENCY_P / 20000)


# ------------------------------------------------------------------ a law outside the vocabulary as good
def _law_case(verdict="explained", kinds=("signed_square",), own=1.7, vocabulary=1.9, offset=0.01):
    """A vocabulary explanation (B_r) and a discovered model whose predictions differ from it by
    a constant-amplitude sine of relative size `offset` on x (pooled NRMSE `offset` exactly)."""
    from valve2d.sim.diagnosis.engine import _law_alternative

    f, amp = 200.0, 1e-4
    t = np.arange(0.0, 0.2, 1e-4)
    tg = _target(10000.0, f, amp)
    tg.info.name = "run_01"
    voc = SimpleNamespace(t=t, x=amp * np.sin(2 * math.pi * f * t), theta=np.zeros_like(t))
    dis = SimpleNamespace(t=t, x=voc.x + offset * amp * np.sin(2 * math.pi * 2 * f * t), theta=np.zeros_like(t))
    entries = [SimpleNamespace(term_kind=k, term="theta'*|theta'|", port="spool_torque",
                               words="a torque on the spool rotation", params={"coefficient": -5e-6}) for k in kinds]
    diag = SimpleNamespace(verdict=verdict, verdict_note="the final model leaves no structure", remaining=[],
                           discovery={})
    disc = SimpleNamespace(indices=[0], final_preds=[dis])
    chosen = [(SimpleNamespace(key="recalibration:B_r"), {})]
    ctx = SimpleNamespace(targets=[tg])
    _law_alternative(diag, ctx, disc, entries, chosen, own, vocabulary, {0: voc})
    return diag


def test_an_outside_law_as_good_as_the_named_term_makes_it_partial():
    diag = _law_case()
    [entry] = diag.remaining
    assert entry.kind == "law form" and entry.recordings == ("run_01",)
    assert entry.size_nrmse == pytest.approx(0.01, rel=0.02)          # the two models' difference over the set
    assert "theta'*|theta'|" in entry.signature and "recalibration:B_r may stand in" in entry.signature
    assert diag.verdict_note.startswith("partial") and diag.discovery["as_good_as_vocabulary"]


@pytest.mark.parametrize("change", [
    {"own": 2.0, "vocabulary": 1.9},      # the data prefer the named term
    {"kinds": ("linear",)},               # a linear term re-weights the linear model: the vocabulary's span
    {"verdict": "unexplained"},           # nothing named to qualify
])
def test_no_law_form_entry_when_the_named_term_is_not_matched(change):
    diag = _law_case(**change)
    assert diag.remaining == [] and not diag.verdict_note.startswith("partial")


# ------------------------------------------------------------------ a set-wide excess is never silent
def test_a_set_wide_finding_no_entry_places_gets_an_excess_entry():
    from valve2d.sim.diagnosis.engine import _set_excess
    from valve2d.sim.diagnosis.structure import Structure

    tg = _target(10000.0, 200.0, 1e-4)
    tg.info.name = "run_01"
    ev = SimpleNamespace(blocks={(0, "theta"): None, (0, "x"): None})
    findings = [{"scope": "whole set", "signal": "theta", "excess_nrmse": 0.009, "noise_nrmse": 0.004, "z": 9.0,
                 "tolerance": 0.0075}]
    [entry] = _set_excess(findings, [], ev, [tg])
    assert entry.kind == "excess" and entry.signal == "theta" and entry.size_nrmse == 0.009
    assert "0.90% excess NRMSE against 0.40% of noise" in entry.signature
    placed = [Structure("theta", "band", ("run_01",), ("sine",), (90.0, 180.0), "", 0.01, 0.002, 5.0)]
    assert _set_excess(findings, placed, ev, [tg]) == []             # already placed by an entry of its signal
    one = [dict(findings[0], scope="run_01")]
    assert _set_excess(one, [], ev, [tg]) == []                       # a recording's: model_structure's own
