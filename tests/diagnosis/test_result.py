"""result.py and report.py: the typed result, its JSON contract, staged outputs."""
import json
import math

import pytest

from valve2d.sim.diagnosis.result import Diagnosis, Explanation, FitFigures, Rejected, SplitNames, rounded


def _entry():
    figs = FitFigures(0.03, 0.01, 0.03, 0.011, 0.029, 0.012, {"theta": 0.03}, {"theta": 0.01}, 4.2, 1.0)
    return Explanation("effect", "rotary_friction", "rotary_friction", {"T_f": 0.008}, {"T_f": (0.007, 0.009)},
                       {"T_f": (0.0075, 0.0085)}, {"T_f": True}, "theta at small stroke", figs)


def test_json_contract_of_an_explanation():
    d = Diagnosis("explained", "done", explanation=[_entry()], rejected=[Rejected("coil_lag", "effect", "coil_lag",
                                                                                   "no", 1)],
                  splits=SplitNames(("a",), ("b",), ("c",)))
    out = d.to_json()
    assert {"verdict", "mismatch", "explanation", "recalibrated", "remaining", "rejected", "splits",
            "nuisances"} <= set(out)
    e = out["explanation"][0]
    assert e["effect"] == "rotary_friction" and e["discovered"] is False
    assert e["interval95"]["T_f"] == [0.007, 0.009]
    assert e["fit"]["test_nrmse_after"] == 0.012
    assert out["splits"] == {"fit": ["a"], "selection": ["b"], "test": ["c"], "notes": []}
    json.dumps(out, allow_nan=False)


def test_an_unexplained_result_claims_nothing():
    d = Diagnosis("unexplained", partial_explanation=[_entry()])
    out = d.to_json()
    assert out["explanation"] == [] and out["recalibrated"] == {}
    assert out["partial_explanation"][0]["effect"] == "rotary_friction"


def test_unknown_verdicts_are_refused_and_numbers_are_json_safe():
    with pytest.raises(ValueError):
        Diagnosis("probably")
    assert rounded(math.nan) is None and rounded(1.23456789, 3) == 1.23
    d = Diagnosis("no_mismatch", scores={"x": math.inf})
    assert d.to_json()["scores"]["x"] is None
