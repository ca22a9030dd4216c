"""A named term that stands in for another law (sim/diagnosis/engine.py `_law_alternative`,
docs/recordings.md 3): turbulent windage on the spool rotation, a torque -c theta'|theta'|,
which the vocabulary expresses only as a viscous B_r.

The describing function of c theta'|theta'| on a sine of speed amplitude W is a viscous
damping of (8 / 3 pi) c W: on recordings that all move at one speed the two laws are one
to first order and the data cannot tell them apart, so B_r may be named but not as the
whole story (a `law form` entry in `remaining`, the windage's coefficient beside it). On
dwells at three amplitudes and three frequencies the equivalent damping varies ninefold in
W and the quadratic law is the one found. The truth is the simulator with the discovery's
own port mechanism (Run.discovered), 0.3 % of full-scale noise."""
import pytest

from valve2d import PAPER, Sine
from valve2d.sim.diagnosis import diagnose, report
from valve2d.sim.discovery import Term
from valve2d.sim.discovery.campaigns import write_campaign

STROKE = PAPER.full_stroke
C_WINDAGE = -8e-6          # N m s^2/rad^2: 8 mN m at the dwells' typical 32 rad/s, 5 % of the viscous torque
WINDAGE = [Term("spool_torque", "signed_square", "theta_dot", C_WINDAGE)]
ONE_SPEED = [(f"run_{k}", Sine(0.3 * STROKE, 120.0), d, "digital") for k, d in enumerate((0.06, 0.07, 0.08, 0.09,
                                                                                          0.10, 0.11))]
SPEEDS = [(f"sine_a{int(100 * a):03d}_f{int(f):03d}", Sine(a * STROKE, f), d, "digital")
          for a in (0.1, 0.3, 0.5) for f, d in ((40.0, 0.12), (120.0, 0.07), (250.0, 0.05))]


def _windage(entry) -> bool:
    return entry["port"] == "spool_torque" and "theta'*|theta'|" in entry["term"]


def test_one_speed_names_b_r_only_beside_the_windage_it_may_stand_in_for(tmp_path):
    write_campaign(tmp_path / "set", WINDAGE, plan=ONE_SPEED, seed=7)
    outcome = diagnose(tmp_path / "set", quick=True, progress=False)
    res = outcome.result
    assert res["verdict"] == "explained" and res["verdict_note"].startswith("partial")
    assert "B_r" in res["recalibrated"]
    [law] = [r for r in res["remaining"] if r["kind"] == "law form"]
    [term] = law["details"]
    assert _windage(term)
    assert term["params"]["coefficient"] == pytest.approx(C_WINDAGE, rel=0.25)
    assert "recalibration:B_r may stand in" in law["signature"]
    assert not any(e.get("discovered") for e in res["explanation"])       # listed, not claimed
    report.write_report(outcome, tmp_path / "d.md", "set")
    [line] = [ln for ln in (tmp_path / "d.md").read_text().splitlines() if "a law outside the vocabulary," in ln]
    assert "against noise" not in line             # a difference between two models, not a residual against noise


def test_several_speeds_find_the_windage_itself(tmp_path):
    write_campaign(tmp_path, WINDAGE, plan=SPEEDS, seed=7)
    res = diagnose(tmp_path, quick=True, progress=False).result
    assert res["verdict"] == "explained"
    [entry] = [e for e in res["explanation"] if e.get("discovered")]
    assert _windage(entry)
    assert entry["params"]["coefficient"] == pytest.approx(C_WINDAGE, rel=0.25)
    lo, hi = entry["interval95"]["coefficient"]
    assert lo < C_WINDAGE < hi
    assert not any(r["kind"] == "law form" for r in res["remaining"])
