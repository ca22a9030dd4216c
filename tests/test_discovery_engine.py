"""`valve2d diagnose` with its discovery stage (docs/physics.md 12, docs/recordings.md 3):
a play in the theta sensor, which no vocabulary effect expresses, ends `explained` with
an entry labelled discovered (never a vocabulary effect), the report's section and the
replayable model file; controls (model-form differences; an offset, hum and coloured
noise) end without a discovered term."""
import json

import numpy as np
import pytest
from scipy.signal import lfilter
from test_discovery_recovery import PLAN

from valve2d import PAPER
from valve2d.sim.cli import main as cli_main
from valve2d.sim.diagnosis import diagnose
from valve2d.sim.discovery import Term, load
from valve2d.sim.discovery.campaigns import write_campaign
from valve2d.sim.effects import VOCABULARY
from valve2d.sim.recording import read_recording, write_recording


@pytest.fixture(scope="module")
def play_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("discovery_engine")
    write_campaign(root / "play", [Term("sensor_theta", "play", "measured", 1.0, 1.5e-3)], plan=PLAN, seed=21)
    out = root / "out"
    out.mkdir()
    return root, out


def test_diagnose_discovers_a_sensor_play_end_to_end(play_run, capsys):
    root, out = play_run
    rc = cli_main(["diagnose", str(root / "play"), "--quick", "--no-progress", "--json", str(out / "d.json"),
                   "--report", str(out / "d.md")])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "verdict: explained; discovered at the sensor_theta port" in printed
    res = json.loads((out / "d.json").read_text())
    assert res["verdict"] == "explained"
    [entry] = res["explanation"]
    assert entry["discovered"] is True and entry["label"] == "discovered"
    assert "effect" not in entry and entry["port"] == "sensor_theta" and entry["shape"] == "play"
    assert entry["params"]["width"] == pytest.approx(1.5e-3, rel=0.3)
    lo, hi = entry["interval95"]["width"]
    assert lo < entry["params"]["width"] < hi
    assert {"nrmse_before", "nrmse_after", "heldout_nrmse_before", "heldout_nrmse_after",
            "test_nrmse_before", "test_nrmse_after"} <= set(entry["fit"])
    assert entry["fit"]["heldout_nrmse_after"] < 0.5 * entry["fit"]["heldout_nrmse_before"]
    assert "play" in entry["words"] and "theta sensor" in entry["words"]
    # what remains is where the theta sensor's play is an input: on the valve rig the recorded theta
    # is inverted to first order in the term (docs/physics.md 12.3), not exactly
    assert all(name.startswith("valve_") for r in res["remaining"] for name in r["recordings"]), res["remaining"]
    d = res["discovery"]
    assert d["found"] and d["splits"]["selection"] and not set(d["splits"]["test"]) & set(d["splits"]["selection"])
    assert d["rollouts"] > 0 and res["timing"]["discovery_s"] > 0
    # never passed off as a vocabulary effect, anywhere in the result
    assert all(e.get("effect") in VOCABULARY for e in res["explanation"] if not e.get("discovered"))
    text = (out / "d.md").read_text()
    assert "## 4. Beyond the vocabulary: discovered terms" in text and "a play (backlash)" in text
    model = load(out / "d_discovered.json")
    assert [t.kind for t in model.terms] == ["play"] and model.terms[0].port == "sensor_theta"


def test_discovered_model_replays_the_recording(play_run, tmp_path):
    root, out = play_run
    rec = root / "play" / "sine_a010_f040.csv"
    sim = tmp_path / "replay.csv"
    assert cli_main(["simulate", "--input", str(rec), "--discovered", str(out / "d_discovered.json"),
                     "--out", str(sim)]) == 0
    recorded, replayed = read_recording(rec), read_recording(sim)
    theta = np.interp(recorded.t, replayed.t, replayed.theta)
    resid = recorded.theta - theta
    sigma = 0.003 * PAPER.full_stroke
    assert np.sqrt(np.mean(resid[200:] ** 2)) < 1.5 * sigma      # the play is in the replay: noise is left


def _coloured(rng, n, scale):
    """Low-passed (AR(1), pole 0.95: a corner near 160 Hz at 20 kHz) noise of RMS `scale`."""
    c = lfilter([1.0], [1.0, -0.95], rng.normal(size=n))
    return scale * c / np.std(c)


def _with_nuisances(path, rng):
    """An offset on theta, 50 Hz hum on x and coloured noise on both, added to every
    recording of a set."""
    fs_theta, fs_x = PAPER.full_stroke, PAPER.screw_lead * PAPER.full_stroke
    for csv in sorted(path.glob("*.csv")):
        rec = read_recording(csv)
        n = len(rec.t)
        cols = {"t": rec.t, "theta": rec.theta + 0.004 * fs_theta + _coloured(rng, n, 0.002 * fs_theta),
                "x": rec.x + 0.003 * fs_x * np.sin(2 * np.pi * 50.0 * rec.t + rng.uniform(0, 2 * np.pi))
                + _coloured(rng, n, 0.002 * fs_x)}
        if rec.u is not None:
            cols["u"] = rec.u
        write_recording(csv, cols, rec.sidecar)


def test_controls_end_without_a_discovered_term(tmp_path):
    """Model-form differences (the truth at a finer step; no stamp lag: that is a sensor
    delay, physics, since no time shift is fitted), then also a rig's nuisances."""
    clean = tmp_path / "clean"
    write_campaign(clean, (), plan=PLAN, seed=31, dt=12.5e-6)
    res = diagnose(clean, quick=True, progress=False, discover=True).result
    assert res["verdict"] == "no_mismatch" and res["discovery"]["found"] is False
    nuisance = tmp_path / "nuisance"
    write_campaign(nuisance, (), plan=PLAN, seed=32, dt=12.5e-6)
    _with_nuisances(nuisance, np.random.default_rng(5))
    res = diagnose(nuisance, quick=True, progress=False, discover=True).result
    assert not any(e.get("discovered") for e in res["explanation"] + res.get("partial_explanation", []))
    assert res["discovery"]["found"] is False or "candidate" in res["discovery"]
