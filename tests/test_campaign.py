"""Synthetic test campaigns (sim/campaign.py) and the blind benchmark's generator
and scorer (benchmarks/blind/)."""
from __future__ import annotations

import importlib.util
import json
import math
import stat
import sys
from pathlib import Path

import numpy as np
import pytest

from valve2d.sim import campaign as C
from valve2d.sim.commands import Sine
from valve2d.sim.effects import VOCABULARY, Effect
from valve2d.sim.errors import Valve2dError
from valve2d.sim.parameters import PAPER
from valve2d.sim.recording import read_recording_set
from valve2d.sim.simulate import Run, simulate

REPO = Path(__file__).resolve().parent.parent
FS = 20000.0


def _load(name):
    path = REPO / "benchmarks" / "blind" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"blind_{name}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def nominal():
    return C.campaign_signals(PAPER)


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    root = tmp_path_factory.mktemp("demo")
    paths = C.demo_campaign(root / "recordings")
    return root, paths


def _files(directory):
    return {p.name: p.read_bytes() for p in sorted(Path(directory).iterdir())}


def test_plan_has_14_recordings_with_whole_periods():
    plan = C.campaign_plan()
    assert len(plan) == 14
    sines = [r for r in plan if isinstance(r.command, Sine)]
    assert len(sines) == 12
    for rec in sines:
        f = rec.command.frequency
        # periods after a 50 ms transient, and an integer number of samples per period
        assert (rec.duration - 0.05) * f >= 5.0
        assert FS / f == round(FS / f)
        assert rec.duration <= 0.4
    amps = sorted({round(r.command.amplitude / PAPER.full_stroke, 6) for r in sines})
    assert amps == [0.1, 0.25, 0.5, 1.0]


def test_same_seed_same_files_other_seed_other_noise(tmp_path):
    eff = [Effect("load_torque", {"T_L": 0.004})]
    C.generate_campaign(tmp_path / "a", effects=eff, seed=11)
    C.generate_campaign(tmp_path / "b", effects=eff, seed=11)
    C.generate_campaign(tmp_path / "c", effects=eff, seed=12)
    a, b, c = _files(tmp_path / "a"), _files(tmp_path / "b"), _files(tmp_path / "c")
    assert len(a) == 28 and a == b
    csvs = [n for n in a if n.endswith(".csv")]
    assert all(a[n] != c[n] for n in csvs)
    assert all(a[n] == c[n] for n in a if n.endswith(".json"))


def test_demo_set_reads_back_rig_like_with_nominal_belief(demo):
    root, paths = demo
    recs = read_recording_set(root / "recordings")
    assert len(recs) == 14 == len(paths)
    for rec in recs:
        assert rec.experiment == "digital"
        assert rec.params == PAPER
        np.testing.assert_allclose(np.diff(rec.t), 1.0 / C.DEMO_SAMPLE_RATE_HZ, rtol=0, atol=1e-12)
        assert rec.t[0] == 0.0
        assert rec.path.read_text().splitlines()[0] == "t,u,theta,x"
        assert set(rec.sidecar) == {"experiment", "params", "description"}


def test_truth_is_outside_the_set_and_nothing_in_the_set_hints_at_it(demo, tmp_path):
    root, _ = demo
    truth_path = root / "recordings_truth.json"
    truth = json.loads(truth_path.read_text())
    assert truth["effects"] == [{"effect": "rotary_friction", "params": {"T_f": 0.010}}]
    inside = list((root / "recordings").iterdir())
    assert len(inside) == 28 and {p.suffix for p in inside} == {".csv", ".json"}
    words = set(VOCABULARY) | {"T_f", "truth", "effect", "friction", "hidden"}
    for p in inside:
        if p.suffix == ".json":
            text = p.read_text()
            assert not any(w in text for w in words), p.name
    with pytest.raises(Valve2dError, match="truth file must lie outside the recording set"):
        C.generate_campaign(tmp_path / "set", truth_path=tmp_path / "set" / "truth.json")
    with pytest.raises(Valve2dError, match="truth file must lie outside the recording set"):
        C.generate_campaign(tmp_path / "set", truth_path=tmp_path / "set" / "sub" / "truth.json")


def test_noise_is_gaussian_white_at_the_stated_fraction_of_full_scale(tmp_path, nominal):
    noise_frac = 0.003
    C.generate_campaign(tmp_path / "n", noise_frac=noise_frac, seed=3, truth_path=tmp_path / "t.json")
    stated = json.loads((tmp_path / "t.json").read_text())["noise_sigma"]
    recs = read_recording_set(tmp_path / "n")
    by_name = {r.name: r for r in recs}
    scale = {"theta": PAPER.full_stroke, "x": PAPER.screw_lead * PAPER.full_stroke}
    for sig in ("theta", "x"):
        res = np.concatenate([getattr(by_name[p.name], sig) - clean[sig]
                              for p, clean in zip(C.campaign_plan(), nominal)])
        sigma = noise_frac * scale[sig]
        assert stated[sig] == pytest.approx(sigma, rel=1e-12)
        n = res.size
        assert n > 50000
        assert abs(res.std() / sigma - 1.0) < 0.02          # standard error ~0.3 %
        assert abs(res.mean()) < 5 * sigma / math.sqrt(n)
        lag1 = np.corrcoef(res[:-1], res[1:])[0, 1]
        assert abs(lag1) < 0.02                              # independent samples
        kurt = np.mean((res - res.mean()) ** 4) / res.var() ** 2
        assert abs(kurt - 3.0) < 0.15                        # Gaussian


def test_noise_free_campaign_is_the_simulation_sampled_at_20_khz(tmp_path):
    C.generate_campaign(tmp_path / "z", noise_frac=0.0)
    recs = {r.name: r for r in read_recording_set(tmp_path / "z")}
    plan = {p.name: p for p in C.campaign_plan()}
    rec, planned = recs["sine_a025_f080"], plan["sine_a025_f080"]
    direct = simulate(Run(planned.command, planned.duration))
    k = round(1.0 / (FS * direct.dt))
    np.testing.assert_allclose(rec.theta, direct.theta[::k][: rec.theta.size], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(rec.x, direct.x[::k][: rec.x.size], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(rec.u, planned.command(rec.t), rtol=1e-9, atol=1e-15)


def test_demo_effect_is_concealed_and_physically_telling(demo, nominal):
    root, _ = demo
    truth = json.loads((root / "recordings_truth.json").read_text())
    measured = C.concealment(PAPER, C.DEMO_EFFECTS, nominal=nominal)
    assert 0.01 <= max(measured.values()) <= 0.05
    # the demo is read at 10 kHz, the concealment measured at 20 kHz: the same physics
    assert truth["concealment_nrmse"] == pytest.approx(measured, rel=0.05)
    # Coulomb friction shows at small stroke and drowns at full stroke
    true = C.campaign_signals(PAPER, C.DEMO_EFFECTS)
    names = [p.name for p in C.campaign_plan()]
    small = C.set_nrmse([true[names.index("sine_a010_f020")]], [nominal[names.index("sine_a010_f020")]])
    full = C.set_nrmse([true[names.index("sine_a100_f020")]], [nominal[names.index("sine_a100_f020")]])
    assert small["theta"] > 2 * full["theta"]
    # with 0.3 % noise, the per-sample difference is of the order of the noise
    assert 0.3 < truth["difference_to_noise"]["theta"] < 10


def test_rig_like_campaign_adds_the_nuisances_it_says(tmp_path):
    """Offsets, hum, coloured noise and quantization are drawn per recording, written to the
    truth (never to the set), and are what the data carry."""
    nz = C.RigNuisances(offset_frac=0.02, hum_frac=(0.004,), white_frac=0.001, red_frac=0.002,
                        quantization_frac=2.0 / 4096)
    plan = [C.PlannedRecording("a", Sine(0.25 * PAPER.full_stroke, 40.0), 0.2, "x", sample_rate_hz=7300.0)]
    C.generate_campaign(tmp_path / "rig", seed=5, nuisances=nz, plan=plan, truth_path=tmp_path / "t.json")
    truth = json.loads((tmp_path / "t.json").read_text())
    drawn = truth["nuisances"]["drawn"]["a"]
    rec = read_recording_set(tmp_path / "rig")[0]
    np.testing.assert_allclose(np.diff(rec.t), 1.0 / 7300.0, rtol=1e-5)
    clean = simulate(Run(plan[0].command, 0.2 + 1e-4))
    for sig in ("theta", "x"):
        resid = getattr(rec, sig) - np.interp(rec.t, clean.t, getattr(clean, sig))
        assert np.mean(resid) == pytest.approx(drawn[sig]["offset"], abs=0.1 * abs(drawn[sig]["offset"]) + 1e-9)
        q = drawn[sig]["quantization_step"]
        steps = getattr(rec, sig) / q
        assert np.allclose(steps, np.round(steps), atol=1e-3)
        [hum] = drawn[sig]["hum"]
        assert hum["frequency_hz"] == 50.0
        w = 2 * np.pi * 50.0 * rec.t
        X = np.column_stack([np.ones_like(w), np.sin(w), np.cos(w)])
        coef = np.linalg.lstsq(X, resid, rcond=None)[0]
        assert np.hypot(coef[1], coef[2]) == pytest.approx(hum["amplitude"], rel=0.3)
    for p in (tmp_path / "rig").iterdir():
        if p.suffix == ".json":
            assert "nuisance" not in p.read_text() and "offset" not in p.read_text()


def test_scaling_to_a_concealment_target(nominal):
    def truth_at(m):
        return (Effect("load_torque", {"T_L": m}),), None
    m, nrmse = C.scale_to_concealment(truth_at, 0.02, 0.05, nominal, m_max=1.0)
    assert max(nrmse.values()) == pytest.approx(0.02, rel=0.1)
    # an independent re-measurement at the returned magnitude agrees
    again = C.concealment(PAPER, truth_at(m)[0], nominal=nominal)
    assert again == pytest.approx(nrmse, rel=1e-9)
    # a truth that changes nothing cannot be scaled: reported, not faked
    assert C.scale_to_concealment(lambda m: ((), {"delta": PAPER.delta * (1 + m)}), 0.02, 0.1,
                                  nominal, m_max=1.0) is None


def test_benchmark_plan_covers_the_categories_and_every_effect():
    gen = _load("generate")
    plan = gen.case_plan(32, seed=1)
    assert len(plan) == 32
    cats = [c for c, _ in plan]
    assert cats.count("none") >= 4 and cats.count("two") >= 4
    # the self-generated benchmark covers the eleven original effects (docs/physics.md 6.1); the
    # rig benchmark (benchmarks/blind/generate_rig.py) covers all of section 6
    assert {k.name for k in gen.EFFECT_KINDS} <= set(VOCABULARY)
    assert {k.name for c, ks in plan if c == "one" for k in ks} == {k.name for k in gen.EFFECT_KINDS}
    assert all(len(ks) == 2 and ks[0].name != ks[1].name for c, ks in plan if c == "two")
    assert set(cats[:4]) == {"none", "one", "two", "recal"}
    assert gen.case_plan(32, seed=1) == plan
    with pytest.raises(SystemExit, match="at least 30"):
        gen.case_plan(10, seed=1)


def _truth(category, effects=(), recal=None):
    return {"case": "case_01", "case_seed": 1001, "category": category, "effects": list(effects),
            "recalibration": recal or {}, "nominal_params": PAPER.to_dict(),
            "concealment_nrmse": {"theta": 0.02, "x": 0.01}}


def test_scoring_rules():
    score = _load("score")
    control = _truth("none")
    assert score.score_case(control, {"verdict": "no_mismatch", "explanation": []})["correct"]
    s = score.score_case(control, {"verdict": "explained", "explanation": [],
                                   "recalibrated": {"J_g": 1.6e-6}})
    assert not s["correct"] and s["wrong"] == ["recal:J_g"]
    # a supply-pressure truth named as a recalibration of p_s is correct
    ps = _truth("one", [{"effect": "supply_pressure", "params": {"p_s": 19e6}}])
    s = score.score_case(ps, {"verdict": "explained", "explanation": [], "recalibrated": {"p_s": 19.5e6}})
    assert s["correct"] and s["param_errors"]["supply_pressure.p_s"] == pytest.approx(0.25)
    # friction found with a 10 % error, plus a wrong claim; the interval is checked
    two = _truth("two", [{"effect": "rotary_friction", "params": {"T_f": 0.01}},
                         {"effect": "sensor_delay", "params": {"tau_x": 0.0, "tau_theta": 4e-5}}])
    diag = {"verdict": "explained",
            "explanation": [{"effect": "rotary_friction", "params": {"T_f": 0.011},
                             "interval95": {"T_f": [0.0105, 0.0115]}},
                            {"effect": "coil_lag", "params": {"tau_e": 1e-5}}]}
    s = score.score_case(two, diag)
    assert not s["correct"] and s["found"] == ["rotary_friction"]
    assert s["missed"] == ["sensor_delay"] and s["wrong"] == ["coil_lag"]
    assert s["param_errors"]["rotary_friction.T_f"] == pytest.approx(0.1)
    assert s["covered"]["rotary_friction.T_f"] is False
    recal = _truth("recal", recal={"h0": 0.1e-3})
    s = score.score_case(recal, {"verdict": "explained", "recalibrated": {"h0": 0.102e-3}})
    assert s["correct"] and s["param_errors"]["h0"] == pytest.approx(0.2)
    assert score.score_case(recal, None)["verdict"] == "failed"
    # C_d and p_s move the bridge's flow gain C_d*sqrt(p_s/rho) alike: a p_s claim for a
    # C_d truth is wrong by name, equivalent by observation; the flow gain is compared
    cd = _truth("recal", recal={"C_d": 0.70})
    p_equiv = PAPER.p_s * (0.70 / PAPER.C_d) ** 2
    s = score.score_case(cd, {"verdict": "explained", "explanation": [
        {"effect": "supply_pressure", "params": {"p_s": p_equiv * 1.02}}]})
    assert not s["correct"] and s["equivalent"] and s["wrong"] == ["supply_pressure"]
    gain_err = s["equivalent_errors"][score.FLOW_GAIN_CLASS]
    true_dev = 0.70 / PAPER.C_d - 1.0
    assert gain_err == pytest.approx((0.70 / PAPER.C_d) * (math.sqrt(1.02) - 1.0) / true_dev, rel=1e-9)
    assert not s["missed_listed_as_equally_good"]
    assert not score.score_case(cd, {"verdict": "explained", "recalibrated": {"h0": 1e-4}})["equivalent"]
    # the truth offered among the alternatives the recordings cannot tell apart
    s = score.score_case(cd, {"verdict": "explained", "explanation": [
        {"effect": "supply_pressure", "params": {"p_s": p_equiv},
         "equally_good": [{"hypothesis": "recalibration:C_d", "params": {"C_d": 0.70}}]}]})
    assert s["missed_listed_as_equally_good"] and s["alternatives"] == ["recal:C_d"]
    assert score.hypothesis_tokens("spool_friction + recalibration:p_s") == {"spool_friction", "supply_pressure"}
    assert score.hypothesis_tokens("sensor_delay[x]") == {"sensor_delay"}


def test_scorer_runs_the_diagnosis_as_a_subprocess(tmp_path, demo):
    """End to end with a stand-in `valve2d` that answers like the diagnosis would."""
    score = _load("score")
    root, _ = demo
    case = tmp_path / "out" / "case_01"
    (case / "recordings").mkdir(parents=True)
    for p in (root / "recordings").glob("sine_a010_f020.*"):
        (case / "recordings" / p.name).write_bytes(p.read_bytes())
    truth = json.loads((root / "recordings_truth.json").read_text())
    truth.update(case="case_01", case_seed=1001, category="one")
    (case / "truth.json").write_text(json.dumps(truth))
    fake = tmp_path / "valve2d"
    fake.write_text(
        f"#!{sys.executable}\n"
        "import json, sys\n"
        "args = sys.argv[1:]\n"
        "assert args[0] == 'diagnose' and args[1].endswith('recordings')\n"
        "out = args[args.index('--json') + 1]\n"
        "json.dump({'verdict': 'explained', 'explanation': [{'effect': 'rotary_friction',"
        " 'params': {'T_f': 0.0095}, 'interval95': {'T_f': [0.009, 0.0105]}}],"
        " 'recalibrated': {}, 'rejected': []}, open(out, 'w'))\n")
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    results = tmp_path / "blind.md"
    assert score.main(["--out", str(tmp_path / "out"), "--valve2d", str(fake),
                       "--results", str(results)]) == 0
    text = results.read_text()
    assert "1 of 1 planned cases scored" in text
    assert "| one | 1 | 1 | 1 | 1/1 | 0 | 5% | 1/1 |" in text
    rows = json.loads((tmp_path / "out" / "score.json").read_text())
    assert rows[0]["score"]["correct"] and rows[0]["run"]["returncode"] == 0
