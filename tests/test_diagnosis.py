"""Mismatch diagnosis end to end (`valve2d diagnose`, sim/diagnosis/) on small
recording sets drawn like a rig's (tests/diagnosis/campaigns.py): offsets,
mains hum, coloured noise, quantization, sample rates that are not multiples
of the replay step, multisines and staircases, a truth simulated at a finer
step than the replay or by the independent tests/oracle.py.

Pinned here (docs/recordings.md, issue "diagnosis on real rig recordings"):
- a control with offset, hum and coloured noise gives no claim;
- a delay offered for a low-pass-like gain loss is not accepted as the whole
  story (`remaining` says what a delay cannot produce);
- an effect is named with an interval that holds the truth, and its test-split
  figure is reported;
- physics outside the vocabulary ends `unexplained`, with its structure;
- one recording with a real mismatch gives a report and a JSON, no crash;
- a recording that is mostly nuisance gets a statement, not a fit;
- bad input gets one line; a failing run leaves earlier outputs intact.

Unit tests of each module are in tests/diagnosis/.
"""
import json
import re
import shutil

import numpy as np
import pytest
from diagnosis import campaigns as K

from valve2d import PAPER, Effect, Sine
from valve2d.sim import campaign as C
from valve2d.sim.cli import main as cli_main
from valve2d.sim.diagnosis import diagnose

DELAYS_AND_GAINS = ("sensor_delay[x]", "sensor_delay[theta]", "sensor_gain[x]", "sensor_gain[theta]")


@pytest.fixture(scope="module")
def sets(tmp_path_factory):
    root = tmp_path_factory.mktemp("sets")
    return {
        "control": K.write_set(root / "control", seed=1),
        "friction": K.write_set(root / "friction", effects=[Effect("rotary_friction", {"T_f": 0.008})], seed=2),
        "lowpass": K.write_set(root / "lowpass", post=K.first_order_lowpass(400.0), seed=3),
        "backlash": K.write_set(root / "backlash", post=K.play(1.5e-3), seed=4),
    }


@pytest.fixture(scope="module")
def outcomes(sets):
    # the vocabulary's verdicts alone: what the discovery stage makes of a residual the
    # vocabulary leaves (the backlash, outside it) is tests/test_discovery_engine.py's
    out = {k: diagnose(v, quick=True, progress=False, discover=False) for k, v in sets.items() if k != "lowpass"}
    out["lowpass"] = diagnose(sets["lowpass"], quick=True, progress=False, only=DELAYS_AND_GAINS, discover=False)
    return out


def _claims(res):
    return [e["effect"] for e in res["explanation"]] + list(res["recalibrated"])


# ------------------------------------------------------------------ controls: no claim
def test_rig_control_with_offset_hum_and_coloured_noise_gives_no_claim(outcomes, sets):
    res = outcomes["control"].result
    assert res["verdict"] == "no_mismatch", (res["mismatch"]["findings"], res["mismatch"]["structure"])
    assert _claims(res) == [] and res["remaining"] == []
    truth = json.loads((sets["control"].parent / "control_truth.json").read_text())["nuisances"]
    for name, by in res["nuisances"].items():
        for sig, nz in by.items():
            drawn = truth[name][sig]
            # the offset is the one put in (to within the noise of a mean), never a physics claim
            assert nz["offset"] == pytest.approx(drawn["offset"], abs=0.25 * abs(drawn["offset"]) + 3e-3 * (
                PAPER.full_stroke if sig == "theta" else PAPER.full_stroke * PAPER.screw_lead))
            assert nz["quantization_step"] == pytest.approx(drawn["quantization_step"], rel=1e-3)
            assert nz["noise"]["spectrum"] == "coloured"
    hum = [h["frequency_hz"] for by in res["nuisances"].values() for nz in by.values() for h in nz.get("hum", [])]
    assert hum.count(50.0) >= 8, hum          # found on most recordings and signals
    # the staircase's jumps that coincide with controller instants are a stated nuisance
    assert res["command_timing"]["r5"]["ambiguous_jumps_s"] == pytest.approx([0.025, 0.05, 0.0751], abs=1e-6)


def test_irregular_sample_times_control_gives_no_claim_and_a_friction_is_found(tmp_path):
    """Jittered sample times (the t column holds the real instants): the model is read there."""
    jitter = C.RigNuisances(offset_frac=0.01, hum_frac=(0.004,), white_frac=0.002, red_frac=0.002,
                            jitter_frac=0.3)
    small = K.STANDARD[:4]
    res = diagnose(K.write_set(tmp_path / "jitter", small, nuisances=jitter, seed=11), quick=True,
                   progress=False).result
    assert res["verdict"] == "no_mismatch", (res["mismatch"]["findings"], res["mismatch"]["structure"])
    assert not any(r["uniform_sampling"] for r in res["recordings"])
    res = diagnose(K.write_set(tmp_path / "jitter_friction", small, nuisances=jitter, seed=12,
                               effects=[Effect("rotary_friction", {"T_f": 0.012})]), quick=True, progress=False).result
    assert res["verdict"] == "explained" and [e["effect"] for e in res["explanation"]] == ["rotary_friction"]


def test_oracle_control_gives_no_claim(tmp_path):
    """The truth from the independent implementation of docs/physics.md, with a rig's nuisances."""
    d = K.oracle_set(tmp_path / "oracle", K.STANDARD[:3], seed=5)
    res = diagnose(d, quick=True, progress=False).result
    assert res["verdict"] == "no_mismatch", (res["mismatch"]["findings"], res["mismatch"]["structure"])
    assert _claims(res) == []


# ------------------------------------------------------------------ explained, with an honest test figure
def test_friction_named_with_an_interval_that_holds_the_truth(outcomes):
    res = outcomes["friction"].result
    assert res["verdict"] == "explained", res["verdict_note"]
    [entry] = res["explanation"]
    assert entry["effect"] == "rotary_friction" and entry["discovered"] is False
    lo, hi = entry["interval95"]["T_f"]
    assert lo <= 0.008 <= hi and entry["params"]["T_f"] == pytest.approx(0.008, rel=0.1)
    splits = res["splits"]
    assert splits["fit"] and splits["selection"] and splits["test"]
    assert not set(splits["test"]) & (set(splits["fit"]) | set(splits["selection"]))
    fit = entry["fit"]
    assert fit["test_nrmse_after"] < 0.5 * fit["test_nrmse_before"]
    assert res["remaining"] == []
    assert res["rejected"] and all(r["why"] for r in res["rejected"])


# ------------------------------------------------------------------ acceptance by structure
def test_a_delay_is_not_the_whole_story_of_a_low_pass_gain_loss(outcomes):
    """x seen through a first-order low-pass (400 Hz) outside the offered vocabulary (delays and
    gains only): a delay takes the phase, it cannot take the gain loss growing with frequency."""
    res = outcomes["lowpass"].result
    whole_story = res["verdict"] == "explained" and not res["remaining"]
    assert not whole_story, res["verdict_note"]
    left = [s for s in res["remaining"] if s["signal"] == "x" and s["kind"] == "line"]
    assert left, res["remaining"]
    assert "gain loss" in left[0]["signature"] and "grows with frequency" in left[0]["signature"]
    if any(e.get("effect") == "sensor_delay" for e in res["explanation"] + res.get("partial_explanation", [])):
        assert "sensor_delay[x] changes no gain" in left[0]["signature"]
    assert left[0]["size_nrmse"] > 3 * left[0]["noise_nrmse"]


def test_unexplained_backlash_outside_the_vocabulary(outcomes):
    res = outcomes["backlash"].result
    assert res["verdict"] == "unexplained"
    assert _claims(res) == []
    assert any(s["signal"] == "theta" for s in res["remaining"])
    # x is untouched by a dead band in the theta sensor: the nominal model leaves no x structure
    assert not any(s["signal"] == "x" for s in res["mismatch"]["structure"])
    assert "dead band" in res["suggestion"]["by_signal"]["theta"]["signature"]


# ------------------------------------------------------------------ any set, bad input, safety
def test_one_recording_with_a_real_mismatch_writes_report_and_json(tmp_path, capsys):
    d = K.write_set(tmp_path / "one", K.plan((Sine(0.1 * K.S, 40.0), 0.2, 10000.0)),
                    effects=[Effect("rotary_friction", {"T_f": 0.015})], seed=6)
    out_json, out_md = tmp_path / "d.json", tmp_path / "d.md"
    rc = cli_main(["diagnose", str(d), "--quick", "--no-progress", "--json", str(out_json), "--report", str(out_md)])
    assert rc == 0, capsys.readouterr().err
    res = json.loads(out_json.read_text())
    assert res["verdict"] in ("explained", "unexplained")
    assert any("one recording" in x for x in res["limitations"])
    assert res["splits"]["selection"] == [] and res["splits"]["test"] == []
    assert out_md.read_text().startswith("# Mismatch diagnosis")


def test_mostly_nuisance_gets_a_statement_not_a_fit(tmp_path):
    """An offset larger than the response on theta: theta is not compared and the report says
    why; with x drowned in hum as well, nothing is left to test and nothing is fitted."""
    one = K.plan((Sine(0.1 * K.S, 40.0), 0.12, 10000.0))
    quiet = C.RigNuisances(white_frac=0.002)
    t_0 = 0.03                                     # rad: the response's amplitude is 0.0126 rad

    def offset(sig, t, y):
        return y + t_0 if sig == "theta" else y
    res = diagnose(K.write_set(tmp_path / "offset", one, nuisances=quiet, post=offset, seed=7), quick=True,
                   progress=False).result
    why = res["not_compared"]["r0"]["theta"]
    assert "offset" in why and "larger than the response" in why
    assert "x" not in res["not_compared"]["r0"]
    assert res["nuisances"]["r0"]["theta"]["offset"] == pytest.approx(t_0, rel=0.02)

    def drowned(sig, t, y):
        hum = 3 * np.std(y) * np.sin(2 * np.pi * 50.0 * t)
        return y + (t_0 if sig == "theta" else hum)
    res = diagnose(K.write_set(tmp_path / "both", one, nuisances=quiet, post=drowned, seed=8), quick=True,
                   progress=False).result
    assert res["verdict"] == "not_testable"
    assert _claims(res) == [] and res["hypotheses"] == []
    assert "hum" in res["not_compared"]["r0"]["x"]


def test_file_names_say_nothing(sets, tmp_path):
    """Renaming the recordings changes nothing but the names."""
    src = sets["control"]
    dst = tmp_path / "renamed"
    dst.mkdir()
    names = {}
    for k, csv in enumerate(sorted(src.glob("*.csv"))):
        new = f"zz{7 - k}_step_sine_chirp"
        names[new] = csv.stem
        shutil.copy(csv, dst / f"{new}.csv")
        shutil.copy(csv.with_suffix(".json"), dst / f"{new}.json")
    a = diagnose(src, quick=True, progress=False).result
    b = diagnose(dst, quick=True, progress=False).result
    assert a["verdict"] == b["verdict"]
    kinds_a = {r["name"]: (r["kind"], r["label"]) for r in a["recordings"]}
    kinds_b = {names[r["name"]]: (r["kind"], r["label"]) for r in b["recordings"]}
    assert kinds_a == kinds_b


def test_cli_json_and_report_contract(sets, tmp_path, capsys):
    out_json, out_md = tmp_path / "d.json", tmp_path / "d.md"
    rc = cli_main(["diagnose", str(sets["friction"]), "--quick", "--no-progress",
                   "--json", str(out_json), "--report", str(out_md)])
    captured = capsys.readouterr()
    assert rc == 0
    assert "verdict: explained; rotary_friction" in captured.out
    assert captured.err == ""                      # no library warning, no progress bar
    res = json.loads(out_json.read_text())
    assert {"verdict", "mismatch", "explanation", "recalibrated", "remaining", "rejected", "splits",
            "nuisances"} <= set(res)
    assert set(res["splits"]) >= {"fit", "selection", "test"}
    assert set(res["mismatch"]["nrmse"]) == {"theta", "x"}
    for loc in res["mismatch"]["located"]:
        assert {"signal", "band_hz", "amplitude_frac", "cycle_region", "share", "summary"} <= set(loc)
    e = res["explanation"][0]
    assert {"effect", "params", "interval95", "evidence", "discovered", "fit"} <= set(e)
    assert {"nrmse_before", "nrmse_after", "heldout_nrmse_before", "heldout_nrmse_after", "test_nrmse_before",
            "test_nrmse_after"} <= set(e["fit"])
    for _name, by in res["nuisances"].items():
        for _sig, nz in by.items():
            assert {"offset", "noise"} <= set(nz) and "sigma_per_sample" in nz["noise"]
    text = out_md.read_text()
    for png in ("traces", "residual_map", "bode", "hypotheses"):
        assert (tmp_path / f"d_{png}.png").stat().st_size > 10_000
        assert f"d_{png}.png" in text
    assert "Test split" in text and "Measurement nuisances" in text


def test_a_failing_run_leaves_earlier_outputs_intact(sets, tmp_path):
    out_md, out_json = tmp_path / "d.md", tmp_path / "d.json"
    out_md.write_text("earlier report\n")
    out_json.write_text('{"earlier": true}\n')
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "r0.csv").write_text("t,u,theta,x\n0,0,0,0\n")
    rc = cli_main(["diagnose", str(broken), "--quick", "--no-progress", "--json", str(out_json),
                   "--report", str(out_md)])
    assert rc == 2
    assert out_md.read_text() == "earlier report\n" and json.loads(out_json.read_text()) == {"earlier": True}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken", "d.json", "d.md"]


# ------------------------------------------------------------------ bad input: one line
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
def test_bad_input_one_line_error(case, sets, tmp_path, capsys):
    breaker, message = BAD[case]
    files = _copy_set(sets["control"], tmp_path / case)
    breaker(files)
    rc = cli_main(["diagnose", str(tmp_path / case), "--quick", "--no-progress",
                   "--report", str(tmp_path / "r.md")])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and err.startswith("valve2d: error: ")
    assert re.search(message, err), err
    assert not (tmp_path / "r.md").exists()


def test_bad_params_file(sets, tmp_path, capsys):
    bad = tmp_path / "p.toml"
    bad.write_text("J_q = 3\n")
    rc = cli_main(["diagnose", str(sets["control"]), "--params", str(bad), "--no-progress",
                   "--report", str(tmp_path / "r.md")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "p.toml: unknown parameter 'J_q'" in err


def test_nominal_belief_from_sidecar_effects_and_params_file(tmp_path):
    """What the sidecars (or --params) state is the nominal model: a set whose sidecars name its
    effect, or whose wrong J_g is corrected by --params, agrees."""
    eff = [Effect("rotary_friction", {"T_f": 0.008})]
    small = K.STANDARD[:4]
    d = K.write_set(tmp_path / "with_effect", small, effects=eff, seed=8, nuisances=C.RigNuisances(white_frac=0.002))
    for side in d.glob("*.json"):
        data = json.loads(side.read_text())
        data["effects"] = [e.to_dict() for e in eff]
        side.write_text(json.dumps(data))
    res = diagnose(d, quick=True, progress=False).result
    assert res["verdict"] == "no_mismatch", res["mismatch"]
    assert res["nominal"]["effects"] == [{"effect": "rotary_friction", "params": {"T_f": 0.008}}]
    heavy = PAPER.replace(J_g=1.8e-6)
    d2 = K.write_set(tmp_path / "heavier_rotor", small, seed=9, nuisances=C.RigNuisances(white_frac=0.002),
                     params=heavy)
    for side in d2.glob("*.json"):            # the sidecars believe the paper's valve
        data = json.loads(side.read_text())
        data["params"] = PAPER.to_dict()
        side.write_text(json.dumps(data))
    pfile = tmp_path / "rig.toml"
    pfile.write_text("J_g = 1.8e-6\n")
    res = diagnose(d2, params_file=pfile, quick=True, progress=False).result
    assert res["verdict"] == "no_mismatch" and res["nominal"]["params_from"] == str(pfile)


# ------------------------------------------------------------------ do the recordings agree on a value?
def _consistency(res, name):
    return next(c for c in res["consistency"] if c["parameter"] == name)


def test_a_gain_that_grows_with_stroke_is_not_one_constant_gain(tmp_path):
    """An x sensor with a cubic term (outside the vocabulary) offered only a constant gain: the
    small-stroke and large-stroke recordings want different gains. The fit's value is not one
    value across the recordings, and the diagnosis says so in `remaining`, never silence."""
    res = diagnose(K.write_set(tmp_path / "cubic", post=K.x_sensor(cubic=0.6), seed=11), quick=True,
                   progress=False, only=("sensor_gain[x]",), discover=False).result
    assert res["verdict"] in ("explained", "unexplained")
    c = _consistency(res, "k_x")
    assert not c["consistent"] and c["p"] < 1e-3, c
    by_name = {e["recording"]: e["value"] for e in c["estimates"]}
    # x_m = x (1 + c (x/S)^2): the effective gain of a 50 % stroke sine exceeds a 10 % one's
    assert by_name["r1"] > by_name["r0"]
    left = [s for s in res["remaining"] if s["kind"] == "parameter consistency"]
    assert left and "k_x" in left[0]["signature"], res["remaining"]
    whole_story = res["verdict"] == "explained" and not res["remaining"]
    assert not whole_story


def test_a_constant_gain_is_one_value_across_the_recordings(tmp_path):
    res = diagnose(K.write_set(tmp_path / "gain", post=K.x_sensor(gain=1.03), seed=12), quick=True,
                   progress=False, only=("sensor_gain[x]",), discover=False).result
    assert res["verdict"] == "explained" and "sensor_gain" in _claims(res)
    c = _consistency(res, "k_x")
    assert c["consistent"] and c["dof"] >= 3, c
    for e in c["estimates"]:          # every recording's own value within its interval of the truth
        assert abs(np.log(e["value"] / 1.03)) < e["half_width_z"], c
    assert not [s for s in res["remaining"] if s["kind"] == "parameter consistency"]


# ------------------------------------------------------------------ a claim must be larger than a mismatch
def test_a_delay_smaller_than_a_mismatch_is_not_claimed_and_a_larger_one_is(tmp_path):
    """A sensor delay of 2 us (a rig's anti-alias filter: model-form error) is not claimed;
    one of 60 us is a real sensor delay, named with its interval. (What withdraws a claim
    the selection rule let through is tests/diagnosis/test_claims.py's.)"""
    small = diagnose(K.write_set(tmp_path / "small", post=K.x_delay(2e-6), seed=21), quick=True,
                     progress=False, only=("sensor_delay[x]",), discover=False).result
    assert "sensor_delay" not in _claims(small)
    large = diagnose(K.write_set(tmp_path / "large", post=K.x_delay(60e-6), seed=22), quick=True,
                     progress=False, only=("sensor_delay[x]",), discover=False).result
    assert large["verdict"] == "explained" and "sensor_delay" in _claims(large)
    e = next(e for e in large["explanation"] if e["effect"] == "sensor_delay")
    lo, hi = e["interval95"]["tau_x"]
    assert lo <= 60e-6 <= hi
