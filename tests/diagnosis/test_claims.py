"""What the diagnosis claims once a hypothesis has passed the selection rule
(sim/diagnosis/engine.py): an effect whose 95 % interval holds its no-effect value
is not claimed; a recalibration whose interval holds the nominal value neither."""
from types import SimpleNamespace

import pytest

from valve2d import PAPER
from valve2d.sim.diagnosis.engine import _null_inside
from valve2d.sim.diagnosis.hypotheses import vocabulary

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
