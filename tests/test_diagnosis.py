"""Mismatch diagnosis (`valve2d diagnose`, sim/diagnosis/): one small campaign per
verdict, the docs/recordings.md JSON contract, the statistics it rests on, and
one-line errors for bad input.

Campaigns are built here with the simulator (short dwells, a step, 20 kHz,
Gaussian noise of 0.3 % of full scale added by the test) so that each
diagnosis runs in a few seconds with --quick.
"""
import json
import math
import shutil

import numpy as np
import pytest

from valve2d import PAPER, Effect, Run, Sine, Step, simulate_batch
from valve2d.sim.cli import main as cli_main
from valve2d.sim.diagnosis import diagnose
from valve2d.sim.diagnosis.describe import describe
from valve2d.sim.diagnosis.noise import band_limit, white_noise_sigma
from valve2d.sim.diagnosis.residuals import evaluate, make_targets
from valve2d.sim.diagnosis.select import split
from valve2d.sim.recording import read_recording_set, write_recording

FS = 20000.0
NOISE_FRAC = 0.003
PLAN = [  # (name, command, duration, experiment): 2 amplitudes x 3 frequencies, a step, a valve-rig dwell
    (f"sine_a{int(100 * a):03d}_f{int(f):03d}", Sine(a * PAPER.full_stroke, f), d, "digital")
    for a in (0.1, 0.5) for f, d in ((40.0, 0.12), (120.0, 0.07), (250.0, 0.05))
] + [("step_a050", Step(0.5 * PAPER.full_stroke, 0.00525), 0.04, "digital"),
     ("valve_a050_f200", Sine(0.5 * PAPER.full_stroke, 200.0), 0.04, "valve")]


def _play(y, half_width):
    """Backlash (play operator) of half-width b: out = clip(out_prev, y - b, y + b)."""
    out = np.empty_like(y)
    v = y[0]
    for i, yi in enumerate(y):
        v = min(max(v, yi - half_width), yi + half_width)
        out[i] = v
    return out


def make_campaign(path, effects=(), params=PAPER, dt=None, time_offset=0.0, theta_post=None, seed=0):
    """Write a small campaign (sidecars carry the NOMINAL parameters, never the truth).

    time_offset shifts the time stamps (a sub-sample convention difference);
    theta_post(theta_true) post-processes the measured theta (physics outside
    the vocabulary)."""
    runs = [Run(cmd, dur, params, tuple(effects), experiment=exp, dt=dt, label=name)
            for name, cmd, dur, exp in PLAN]
    results = simulate_batch(runs)
    rng = np.random.default_rng(seed)
    sigma = {"theta": NOISE_FRAC * PAPER.full_stroke, "x": NOISE_FRAC * PAPER.screw_lead * PAPER.full_stroke}
    for (name, cmd, dur, exp), res in zip(PLAN, results):
        t = np.arange(int(dur * FS) + 1) / FS
        theta = np.interp(t - time_offset, res.t, res.theta)
        if theta_post is not None and exp == "digital":
            theta = theta_post(theta)
        x = np.interp(t - time_offset, res.t, res.x)
        cols = {"t": t, "u": cmd(t)} if exp == "digital" else {"t": t}
        cols.update(theta=theta + rng.normal(0, sigma["theta"], t.shape), x=x + rng.normal(0, sigma["x"], t.shape))
        write_recording(path / f"{name}.csv", cols, {"experiment": exp, "params": PAPER.to_dict(),
                                                      "description": "test campaign"})
    return path


@pytest.fixture(scope="module")
def campaigns(tmp_path_factory):
    root = tmp_path_factory.mktemp("campaigns")
    return {
        # honest model-form differences: finer integration step, time stamps 20 us late
        "none": make_campaign(root / "none", dt=12.5e-6, time_offset=20e-6, seed=1),
        "friction": make_campaign(root / "friction", effects=[Effect("rotary_friction", {"T_f": 0.008})], seed=2),
        "backlash": make_campaign(root / "backlash", theta_post=lambda th: _play(th, 1.5e-3), seed=3),
    }


@pytest.fixture(scope="module")
def outcomes(campaigns):
    # the vocabulary alone (discover=False): tests/test_discovery_engine.py runs the discovery stage
    return {k: diagnose(v, quick=True, progress=False, discover=False) for k, v in campaigns.items()}


# ------------------------------------------------------------------ verdicts
def test_no_mismatch_despite_model_form_differences(outcomes):
    """Nominal + noise, simulated at a different step and stamped 20 us late: no effect claimed."""
    res = outcomes["none"].result
    assert res["verdict"] == "no_mismatch", res["mismatch"]["findings"]
    assert res["explanation"] == [] and res["recalibrated"] == {}
    # the sub-sample shift was found as a nuisance (model read at t - s, s ~ +20 us)
    assert res["time_shift_s"]["nominal"] == pytest.approx(20e-6, abs=6e-6)
    # the noise estimate is the one put in (0.3 % of full scale), within 5 %
    assert res["noise"]["sigma_per_sample"]["theta"] == pytest.approx(NOISE_FRAC * PAPER.full_stroke, rel=0.05)


def test_explained_rotary_friction(outcomes):
    res = outcomes["friction"].result
    assert res["verdict"] == "explained"
    [entry] = res["explanation"]
    assert entry["effect"] == "rotary_friction"
    T_f = entry["params"]["T_f"]
    lo, hi = entry["interval95"]["T_f"]
    assert T_f == pytest.approx(0.008, rel=0.05)
    assert lo <= 0.008 <= hi and lo < T_f < hi
    assert entry["identifiable"]["T_f"]
    fit = entry["fit"]
    assert fit["heldout_nrmse_after"] < 0.5 * fit["heldout_nrmse_before"]
    assert fit["nrmse_after"] < fit["nrmse_before"]
    # the residual was located at small strokes, where friction matters
    top = res["mismatch"]["located"][0]
    assert top["amplitude_frac"][1] <= 0.15
    assert res["rejected"], "the other hypotheses are listed with reasons"
    assert all(r["why"] for r in res["rejected"])


def test_unexplained_backlash_outside_the_vocabulary(outcomes):
    """A dead band in the theta sensor linkage: no effect of docs/physics.md 6 expresses it."""
    res = outcomes["backlash"].result
    assert res["verdict"] == "unexplained"
    assert res["explanation"] == [] and res["recalibrated"] == {}
    assert any(e["signal"] == "theta" for e in res["mismatch"]["located"])
    # x is untouched by the sensor's backlash: its residual stays at noise level
    assert res["mismatch"]["excess_nrmse"]["x"] < 0.0075
    sug = res["suggestion"]["by_signal"]
    assert "theta" in sug and "dead band" in sug["theta"]["signature"]
    assert sug["theta"]["parameters"]["half_width"] == pytest.approx(1.5e-3, rel=0.1)


def test_nominal_belief_from_sidecar_effects_and_params_file(tmp_path):
    """What the sidecars (or --params) state is the nominal model: a campaign whose
    sidecars name its effect, or whose wrong J_g is corrected by --params, agrees."""
    eff = [Effect("rotary_friction", {"T_f": 0.008})]
    d = make_campaign(tmp_path / "with_effect", effects=eff, seed=4)
    for side in d.glob("*.json"):
        data = json.loads(side.read_text())
        data["effects"] = [e.to_dict() for e in eff]
        side.write_text(json.dumps(data))
    res = diagnose(d, quick=True, progress=False).result
    assert res["verdict"] == "no_mismatch"
    assert res["nominal"]["effects"] == [{"effect": "rotary_friction", "params": {"T_f": 0.008}}]
    d2 = make_campaign(tmp_path / "heavier_rotor", params=PAPER.replace(J_g=1.8e-6), seed=5)
    pfile = tmp_path / "rig.toml"
    pfile.write_text("J_g = 1.8e-6\n")
    res = diagnose(d2, params_file=pfile, quick=True, progress=False).result
    assert res["verdict"] == "no_mismatch" and res["nominal"]["params_from"] == str(pfile)


# ------------------------------------------------------------------ contract
def test_cli_json_and_report_contract(campaigns, tmp_path, capsys):
    out_json, out_md = tmp_path / "d.json", tmp_path / "d.md"
    rc = cli_main(["diagnose", str(campaigns["friction"]), "--quick", "--no-progress",
                   "--json", str(out_json), "--report", str(out_md)])
    assert rc == 0
    assert "verdict: explained; rotary_friction" in capsys.readouterr().out
    res = json.loads(out_json.read_text())
    assert set(res["mismatch"]["nrmse"]) == {"theta", "x"}
    for loc in res["mismatch"]["located"]:
        assert {"signal", "band_hz", "amplitude_frac", "cycle_region", "share", "summary"} <= set(loc)
        assert 0 < loc["share"] <= 1
    e = res["explanation"][0]
    assert {"effect", "params", "interval95", "evidence", "fit"} <= set(e)
    assert {"nrmse_before", "nrmse_after", "heldout_nrmse_before", "heldout_nrmse_after"} <= set(e["fit"])
    assert isinstance(res["recalibrated"], dict) and isinstance(res["rejected"], list)
    assert res["timing"]["rollouts"] > 0 and res["timing"]["wall_s"] > 0
    text = out_md.read_text()
    for png in ("traces", "residual_map", "bode", "hypotheses"):
        assert (tmp_path / f"d_{png}.png").stat().st_size > 10_000
        assert f"d_{png}.png" in text


# ------------------------------------------------------------------ statistics
def test_noise_estimate_from_fourth_difference():
    """MAD of the 4th difference recovers white-noise sigma under a 300 Hz sine and a step."""
    rng = np.random.default_rng(7)
    t = np.arange(8000) / FS
    clean = 0.05 * np.sin(2 * np.pi * 300 * t) + 0.02 * (t > 0.2)
    for sigma in (1e-5, 1e-4, 1e-3):
        assert white_noise_sigma(clean + rng.normal(0, sigma, t.shape)) == pytest.approx(sigma, rel=0.06)


def test_band_noise_gain_matches_monte_carlo():
    band = band_limit(FS, PAPER.T)
    assert band.cutoff_hz == pytest.approx(1000.0)
    rng = np.random.default_rng(3)
    w = rng.normal(0, 1.0, (40, 4000))
    measured = np.sqrt(np.mean(band.apply(w)[:, 200:-200] ** 2))
    assert measured == pytest.approx(band.noise_gain, rel=0.03)
    # ripple at the PWM frequency 1/T = 2 kHz is suppressed, 200 Hz passes
    t = np.arange(4000) / FS
    assert np.std(band.apply(np.sin(2 * np.pi * 2000 * t))[200:-200]) < 0.005
    assert np.std(band.apply(np.sin(2 * np.pi * 200 * t))[200:-200]) == pytest.approx(1 / math.sqrt(2), rel=1e-3)


def test_describe_and_split(campaigns):
    recs = read_recording_set(campaigns["none"])
    infos = [describe(r, PAPER.full_stroke) for r in recs]
    by = {i.name: i for i in infos}
    assert by["sine_a010_f120"].kind == "sine"
    assert by["sine_a010_f120"].frequency_hz == pytest.approx(120.0, rel=1e-3)
    assert by["sine_a050_f040"].amplitude_frac == pytest.approx(0.5, rel=0.01)
    assert by["step_a050"].kind == "step" and by["step_a050"].amplitude_frac == pytest.approx(0.5, rel=0.01)
    assert by["valve_a050_f200"].experiment == "valve" and by["valve_a050_f200"].frequency_hz == pytest.approx(200.0)
    fit_idx, held = split(infos)
    assert sorted(fit_idx + held) == list(range(len(recs))) and not set(fit_idx) & set(held)
    for side in (fit_idx, held):   # both amplitudes on both sides of the split
        assert {round(infos[i].amplitude_frac, 1) for i in side if infos[i].kind == "sine"} == {0.1, 0.5}


def test_time_shift_is_recovered(campaigns):
    """The aligned comparison reads the model at t - s; s is fitted within half a sample."""
    from valve2d.sim.diagnosis.replay import Replayer, Spec

    recs = read_recording_set(campaigns["none"])[:3]
    infos = [describe(r, PAPER.full_stroke) for r in recs]
    targets = make_targets(recs, infos, PAPER.T)
    preds = Replayer(recs).predict([Spec(PAPER)], [0, 1, 2])[0]
    ev = evaluate(targets, preds, [0, 1, 2])
    assert ev.shift == pytest.approx(20e-6, abs=6e-6)
    assert abs(ev.shift) <= 0.5 / FS * (1 + 1e-9)


# ------------------------------------------------------------------ bad input
def _copy_set(src, dst, n=2):
    dst.mkdir()
    for csv in sorted(src.glob("*.csv"))[:n]:
        shutil.copy(csv, dst / csv.name)
        shutil.copy(csv.with_suffix(".json"), dst / csv.with_suffix(".json").name)
    return sorted(dst.glob("*.csv"))


def _edit_rows(path, fn):
    lines = path.read_text().splitlines()
    path.write_text("\n".join(fn(lines)) + "\n")


def _set_field(lines, row, col, value):
    f = lines[row].split(",")
    f[col] = value
    lines[row] = ",".join(f)
    return lines


def _edit_sidecar(path, **params):
    side = path.with_suffix(".json")
    d = json.loads(side.read_text())
    d["params"].update(params)
    side.write_text(json.dumps(d))


BAD = {
    "empty": (lambda files: [f.unlink() or f.with_suffix(".json").unlink() for f in files],
              r"no recordings \(\*\.csv\) in this directory"),
    "nan": (lambda files: _edit_rows(files[1], lambda L: _set_field(L, 10, 2, "nan")),
            r"column 'theta' has a non-finite value \(nan\) at row 11"),
    "t_not_increasing": (lambda files: _edit_rows(files[1], lambda L: L[:20] + [L[21], L[20]] + L[22:]),
                         r"column 't' is not strictly increasing"),
    "missing_column": (lambda files: _edit_rows(files[0], lambda L: [",".join(r.split(",")[:3]) for r in L]),
                       r"missing column 'x' \(header: t,u,theta\)"),
    "unknown_parameter": (lambda files: _edit_sidecar(files[0], J_gg=1.0), r"unknown parameter 'J_gg'"),
    "x_in_mm": (lambda files: _edit_rows(files[1], lambda L: [L[0]] + [
        ",".join(r.split(",")[:3] + [repr(1000 * float(r.split(",")[3]))]) for r in L[1:]]),
                r"it looks like millimetres: x must be in metres"),
    "mixed_valves": (lambda files: _edit_sidecar(files[1], J_g=2.0e-6),
                     r"recordings of different valves mixed in one set: .* differ in J_g"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_one_line_error(case, campaigns, tmp_path, capsys):
    breaker, message = BAD[case]
    files = _copy_set(campaigns["none"], tmp_path / case)
    breaker(files)
    rc = cli_main(["diagnose", str(tmp_path / case), "--quick", "--no-progress",
                   "--report", str(tmp_path / "r.md")])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and err.startswith("valve2d: error: ")
    import re

    assert re.search(message, err), err
    assert not (tmp_path / "r.md").exists()


def test_bad_params_file(campaigns, tmp_path, capsys):
    bad = tmp_path / "p.toml"
    bad.write_text("J_q = 3\n")
    rc = cli_main(["diagnose", str(campaigns["none"]), "--params", str(bad), "--no-progress",
                   "--report", str(tmp_path / "r.md")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "p.toml: unknown parameter 'J_q'" in err
