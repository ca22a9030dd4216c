"""Discovery (docs/physics.md 12): a term outside the vocabulary concealed at each port
type is recovered at its port, with its shape and its coefficient within 30 %; the
no-effect control ends without a discovered term.

The truths are the simulator plus the discovery's own port mechanism (Run.discovered),
sampled at 20 kHz with 0.3 % of full-scale noise: a test of recovery. Each concealed
term changes the set by 1-4 % NRMSE, above the model-form tolerance and comparable to
the per-sample noise. The stage is called as the engine calls it: on the set replayed on
its nominal model (engine.replay_nominal: rest start, command timing, nuisances, noise
spectrum), with the engine's own three splits (engine.three_splits: fit, selection, test).
"""
import math

import pytest

from valve2d import PAPER, Sine, Step
from valve2d.sim.diagnosis.engine import replay_nominal, three_splits
from valve2d.sim.discovery import Term, discover
from valve2d.sim.discovery.campaigns import write_campaign

STROKE = PAPER.full_stroke
# Dwells on a 3 x 3 amplitude x frequency grid: the engine's split deals a grid like a Latin
# square (select.split), so that each of fit, selection and test holds every amplitude and every
# frequency once; the valve-rig dwells fall in the fit and the selection split.
PLAN = [(f"sine_a{int(100 * a):03d}_f{int(f):03d}", Sine(a * STROKE, f), d, "digital")
        for a in (0.1, 0.3, 0.5) for f, d in ((40.0, 0.12), (120.0, 0.07), (250.0, 0.05))] + [
    ("step_a050", Step(0.5 * STROKE, 0.00525), 0.04, "digital"),
    ("valve_a050_f120", Sine(0.5 * STROKE, 120.0), 0.07, "valve"),
    ("valve_a010_f120", Sine(0.1 * STROKE, 120.0), 0.07, "valve")]
SOFT = PAPER.replace(k_t=3.0)     # an elastomer coupling: its twist is visible below 1 kHz

# case: (valve, concealed terms, expected port, expected shape, {parameter: true value})
CASES = {
    "rotor_2z_harmonic": (PAPER, [Term("rotor_torque", "sine", "electrical_angle", 0.008, 2.0, 0.0)],
                          "rotor_torque", "harmonic", {"amplitude": 0.008}),
    "spool_cubic_spring": (PAPER, [Term("spool_torque", "cube", "theta", -80.0)],
                           "spool_torque", "cubic", {"coefficient": -80.0}),
    "coupling_cubic": (SOFT, [Term("coupling_torque", "cube", "twist", 1000.0)],
                       "coupling_torque", "cubic", {"coefficient": 1000.0}),
    "slide_ripple_330hz": (PAPER, [Term("slide_force", "sine", "time", 100.0, 2 * math.pi * 330.0)],
                           "slide_force", "periodic", {"amplitude": 100.0, "frequency_hz": 330.0}),
    "chamber_leak_abs_e": (PAPER, [Term("chamber_flow", "abs", "error", -0.006)],
                           "chamber_flow", "abs", {"coefficient": -0.006}),
    "theta_sensor_play": (PAPER, [Term("sensor_theta", "play", "measured", 1.0, 1.5e-3)],
                          "sensor_theta", "play", {"coefficient": 1.0, "width": 1.5e-3}),
}


def _discover(path):
    nominal = replay_nominal(path)
    splits = three_splits(nominal.infos, nominal.evaluation(), nominal.compared)
    return discover(nominal.replayer, nominal.targets, nominal.nominal, splits)


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    root = tmp_path_factory.mktemp("discovery")
    out = {}
    for n, (name, (params, terms, *_)) in enumerate(CASES.items()):
        write_campaign(root / name, terms, params=params, plan=PLAN, seed=10 + n)
        out[name] = _discover(root / name)
    # honest model-form differences only: a finer integration step (time stamps are not one:
    # a lag between stamp and sample is a sensor delay, physics, and no time shift is fitted)
    write_campaign(root / "control", (), plan=PLAN, seed=99, dt=12.5e-6)
    out["control"] = _discover(root / "control")
    return out


@pytest.mark.parametrize("case", sorted(CASES))
def test_concealed_term_recovered_at_its_port_with_its_shape(results, case):
    _, _, port, shape, truth = CASES[case]
    res = results[case]
    assert res.found, res.note
    [entry] = res.entries()
    assert entry["discovered"] is True and "effect" not in entry
    assert entry["shape"] == shape, entry["words"]
    if entry["port"] != port:
        # an observationally equivalent port, stated as such: a force on the slide at one
        # frequency moves x through the bridge's stiffness (2.2e7 N/m) as a line on the x
        # sensor or a chamber flow at that frequency would, each recording's phase free. The
        # true port must then be among the equally good alternatives, with its coefficient
        alternatives = {j.port: j for j in res.equally_good}
        assert port in alternatives, (entry["words"], sorted(alternatives))
        assert any(port in alt["ports"] for alt in entry["equally_good"]), entry["equally_good"]   # stated
        amplitude = abs(alternatives[port].fit.values[0])
        assert amplitude == pytest.approx(truth["amplitude"], rel=0.3), alternatives[port].fit.values
    else:
        for name, value in truth.items():
            assert entry["params"][name] == pytest.approx(value, rel=0.3), (name, entry["params"])
    # held out: the fit split fitted it, the selection split chose it, the test split only reports it
    fit = entry["fit"]
    assert fit["heldout_nrmse_after"] < fit["heldout_nrmse_before"]
    assert fit["test_nrmse_after"] < fit["test_nrmse_before"]
    assert entry["words"] and entry["term"]


def test_intervals_cover_the_truth_where_the_fit_is_the_truths_form(results):
    """The refit's 95 % intervals (diagnosis/fit.py's sandwich and profile) hold the true
    coefficient of the cases whose truth is exactly a library term."""
    for case in ("rotor_2z_harmonic", "spool_cubic_spring", "chamber_leak_abs_e"):
        _, _, _, _, truth = CASES[case]
        [entry] = results[case].entries()
        name, value = next(iter(truth.items()))
        lo, hi = entry["interval95"][name]
        assert lo <= value <= hi, (case, lo, value, hi)


def test_ports_ranked_by_what_the_residual_can_come_from(results):
    """A slide or chamber term leaves theta clean: the rotation's ports rank below them;
    a theta-sensor term shows in theta (and in x only on the valve rig)."""
    ranked = [p["port"] for p in results["chamber_leak_abs_e"].ports]
    assert ranked.index("chamber_flow") < ranked.index("spool_torque")
    assert ranked.index("slide_force") < ranked.index("rotor_torque")
    play = {p["port"]: p for p in results["theta_sensor_play"].ports}
    assert play["sensor_theta"]["score"] > play["slide_force"]["score"]


def test_control_ends_without_a_discovered_term(results):
    res = results["control"]
    assert not res.found
    assert res.entries() == []
    assert res.note


def test_periodic_term_reports_its_line(results):
    res = results["slide_ripple_330hz"]
    [line] = [ln for ln in res.lines if abs(ln["frequency_hz"] - 330.0) < 1.0]
    assert line["frequency_sd_hz"] < 1.0
    assert len(line["recordings"]) >= 2
