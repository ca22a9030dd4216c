"""select.py: the three-way split works for any set and never reads a name."""
import pytest

from valve2d.sim.diagnosis.describe import RecordingInfo
from valve2d.sim.diagnosis.select import split


def _info(name, kind, amp, f=None, key=None):
    return RecordingInfo(name, "digital", kind, amp, f, (f,) if f else (), (0.0, 0.0), 20000.0, 0.1,
                         content_key=key or f"{kind}{amp}{f}")


GRID = [_info(f"s{a}{f}", "sine", a, f) for a in (0.1, 0.25, 0.5, 1.0) for f in (20.0, 80.0, 200.0)]


def test_latin_square_keeps_every_amplitude_and_frequency_in_every_part():
    infos = GRID + [_info("st", "step", 0.5), _info("ch", "chirp", 0.25)]
    sp = split(infos)
    parts = (sp.fit, sp.selection, sp.test)
    assert sorted(sp.fit + sp.selection + sp.test) == list(range(len(infos)))
    for part in parts:
        assert {infos[i].amplitude_frac for i in part if infos[i].kind == "sine"} >= {0.1, 0.25, 0.5, 1.0} - \
            ({1.0} if len(part) < 4 else set())
        assert {infos[i].frequency_hz for i in part if infos[i].kind == "sine"} == {20.0, 80.0, 200.0}
    assert all(len(p) >= 4 for p in parts)


@pytest.mark.parametrize("n, sizes", [(1, (1, 0, 0)), (2, (1, 1, 0)), (3, (1, 1, 1))])
def test_small_sets_say_what_they_can(n, sizes):
    infos = [_info(f"r{k}", "other", 0.1 * (k + 1)) for k in range(n)]
    sp = split(infos)
    assert (len(sp.fit), len(sp.selection), len(sp.test)) == sizes
    assert sp.judge == (sp.selection or sp.fit)


def test_names_do_not_matter_and_the_most_affected_are_dealt_first():
    a = [_info(f"r{k}", "other", 0.2, key=f"k{k}") for k in range(6)]
    b = [_info(f"zz{9 - k}", "other", 0.2, key=f"k{k}") for k in range(6)]
    assert split(a) == split(b)
    severity = [0.0, 0.0, 9.0, 8.0, 7.0, 0.0]
    sp = split(a, severity)
    assert {2, 3, 4} & set(sp.fit) and {2, 3, 4} & set(sp.selection) and {2, 3, 4} & set(sp.test)


def test_of_two_that_explain_alike_the_one_that_assumes_less():
    """The tie-break charge counts what an effect assumes: breakaway_friction ties T_f to its
    knob (T_f = T_s/2), rotary_friction (the Coulomb law it generalises) assumes nothing, the
    voltage drive holds R_ph where coil_lag (its limit) holds nothing."""
    from valve2d import PAPER
    from valve2d.sim.diagnosis.hypotheses import vocabulary
    from valve2d.sim.diagnosis.select import ASSUMPTION_CHARGE, PENALTY_PER_PARAMETER, assumptions

    h = {x.key: x for x in vocabulary(PAPER)}
    assert assumptions(h["rotary_friction"]) == 0 and assumptions(h["coil_lag"]) == 0
    assert assumptions(h["breakaway_friction"]) == 1
    assert assumptions(h["voltage_drive"]) >= 1
    assert 0 < ASSUMPTION_CHARGE < 0.2 * PENALTY_PER_PARAMETER   # never outweighs a fitted parameter
