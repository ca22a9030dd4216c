"""Design and tolerance studies (`valve2d sweep`, sim/study/).

* the study file is validated before any work: one line naming file, table, key,
  value and unit;
* the draws follow the distributions the file names (moments, bounds, Latin
  hypercube strata) and are reproducible from the seed, parameter by parameter;
* the bandwidth search agrees with `valve2d bode` (sim/frequency.py's sweep and
  bandwidth) on the nominal valve;
* a valve's result does not depend on its chunk, its batch or the backend (local
  rollout threads against Ray actors, bit for bit);
* a killed run leaves its parts intact and a rerun resumes from them;
* Parquet and CSV outputs hold the same numbers; the summary figure is written, and
  the sensitivities are right on a table whose answer is known;
* a valve that blows up is isolated; the diagnosis uses each valve's parameters as
  its nominal belief.
"""
import csv
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest
from scipy import stats

from valve2d import PAPER, Run, Sine, Step, simulate_batch
from valve2d.sim import frequency
from valve2d.sim.cli import main
from valve2d.sim.errors import NumericalInstability, Valve2dError
from valve2d.sim.recording import write_recording
from valve2d.sim.study import characterise as characterise_module
from valve2d.sim.study import load_study, run_study, valve_set
from valve2d.sim.study.bandwidth import BandwidthSearch, start_frequency
from valve2d.sim.study.summary import sensitivities
from valve2d.sim.study.valves import probabilities

REPO = Path(__file__).resolve().parents[1]


def write_study(path: Path, text: str) -> Path:
    path.write_text(textwrap.dedent(text))
    return path


SMALL = """
    [study]
    name = "small"
    seed = 7
    valves = {valves}
    [parameters.h0]
    distribution = "truncnormal"
    sd = 2e-6
    low = 0.105e-3
    high = 0.115e-3
    [parameters.C_d]
    distribution = "uniform"
    low = 0.58
    high = 0.66
    [characterise.{what}]
    {body}
    [output]
    chunk_size = {chunk}
"""
BODE_ONE_POINT = "amplitudes = [0.25]\n    frequencies_hz = [150]"


def small_study(tmp_path, valves=4, what="bode", body=BODE_ONE_POINT, chunk=2, name="s.toml"):
    return write_study(tmp_path / name, SMALL.format(valves=valves, what=what, body=body, chunk=chunk))


# ---------------------------------------------------------------------------
# the study file
# ---------------------------------------------------------------------------
BAD = [
    ("[study]\nvalves = 3\n[parameters.h0]\ndistribution = 'normal'\nsd = -1e-6\n[characterise.bandwidth]\n",
     r"bad\.toml: \[parameters\.h0\] sd = -1e-06 m: must be positive"),
    ("[study]\nvalves = 3\n[parameters.h0]\ndistribution = 'gauss'\nsd = 1e-6\n[characterise.bandwidth]\n",
     r"\[parameters\.h0\] distribution = 'gauss': is not known \(known: normal, truncnormal"),
    ("[study]\nvalves = 3\n[parameters.h1]\ndistribution = 'normal'\nsd = 1e-6\n[characterise.bandwidth]\n",
     r"\[parameters\.h1\]: 'h1' is not a parameter of docs/physics\.md section 5"),
    ("[study]\nvalves = 3\n[parameters.h0]\ndistribution = 'normal'\nsd = '1 um'\n[characterise.bandwidth]\n",
     r"\[parameters\.h0\] sd = '1 um': must be a number \[m\]"),
    ("[study]\nvalves = 3\n[parameters.h0]\ndistribution = 'normal'\n[characterise.bandwidth]\n",
     r"\[parameters\.h0\]: a normal distribution needs sd or sd_rel"),
    ("[study]\nvalves = 3\n[parameters.Z]\ndistribution = 'normal'\nsd = 1\n[characterise.bandwidth]\n",
     r"\[parameters\.Z\] distribution = 'normal': Z is a whole number"),
    (("[study]\nvalves = 3\n[parameters.h0]\ndistribution = 'triangular'\nlow = 1e-4\nhigh = 1.2e-4\n"
     "mode = 2e-4\n[characterise.bandwidth]\n"), r"\[parameters\.h0\] mode = 0\.0002 m: must lie in \[low, high\]"),
    (("[study]\nvalves = 3\n[parameters.h0]\ndistribution = 'normal'\nsd = 1e-6\n"
     "[characterise.bandwidth]\nstrokes = [0.25, 2]\n"),
     r"\[characterise\.bandwidth\] strokes = \[0\.25, 2\]: must be fractions of full stroke in \(0, 1\]"),
    (("[study]\nvalves = 3\n[parameters.h0]\ndistribution = 'normal'\nsd = 1e-6\n"
     "[characterise.bode]\namplitudes = [0.25]\nfrequencies_hz = [100, 1200]\n"),
     r"\[characterise\.bode\] frequencies_hz = \[100, 1200\]: must be frequencies in \(0, 1000\) Hz"),
    (("[study]\nvalves = 3\n[parameters.h0]\ndistribution = 'normal'\nsd = 1e-6\n[grid]\nh0 = [1e-4]\n"
     "[characterise.bandwidth]\n"), r"\[grid\]: h0 is already set in \[parameters\.h0\]"),
    ("[fixed]\nh0 = 0.2\n[characterise.bandwidth]\n",
     r"\[fixed\] parameters: h0 = 0\.2 m is outside its physical range \[1e-08, 0\.02\] m"),
    ("[effects.rotary_friction]\nT_f = 5\n[characterise.bandwidth]\n",
     r"\[effects\.rotary_friction\] effect rotary_friction: T_f = 5 N m is outside its physical range"),
    ("[effects.rotary_fiction]\nT_f = 0.001\n[characterise.bandwidth]\n",
     r"\[effects\]: unknown effect 'rotary_fiction'"),
    ("[simulation]\ndt = 3e-5\n[characterise.bandwidth]\n",
     r"\[simulation\] dt = 3e-05: must divide the controller's sample period T = 0\.0005 s"),
    ("[study]\nvalves = 3\n[parameters.h0]\ndistribution = 'normal'\nsd = 1e-6\n",
     r"nothing to characterise"),
    ("[study]\nvalves = 3\n[characterise.bandwidth]\n",
     r"\[study\] valves = 3: needs at least one \[parameters\.NAME\]"),
    ("[study]\nvalves = 0\n[parameters.h0]\ndistribution = 'normal'\nsd = 1e-6\n[characterise.bandwidth]\n",
     r"\[study\] valves = 0: must be at least 1"),
    ("[studdy]\n", r"unknown table \[studdy\]"),
    ("[study\nvalves = 3\n", r"bad\.toml: not valid TOML"),
    ("[output]\nformat = 'xlsx'\n[characterise.bandwidth]\n", r"\[output\] format = 'xlsx': is not known"),
]


@pytest.mark.parametrize("text, message", BAD, ids=[f"bad{i}" for i in range(len(BAD))])
def test_study_file_errors_name_file_key_value_unit(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(Valve2dError, match=message):
        study = load_study(path)
        valve_set(study)


def test_bad_draws_and_table_cells_are_named_before_any_work(tmp_path):
    path = write_study(tmp_path / "wide.toml", """
        [study]
        valves = 50
        [parameters.h0]
        distribution = "normal"
        sd = 1e-4
        [characterise.bandwidth]
    """)
    with pytest.raises(Valve2dError, match=r"wide\.toml: valve \d+: draw \d+ of normal \[parameters\.h0\] "
                                           r"\(a normal draw can land anywhere.*h0 = -[\d.e-]+ m is outside"):
        valve_set(load_study(path))
    (tmp_path / "m.csv").write_text("valve,h0,C_d\nA,0.11e-3,0.61\nB,0.11 mm,0.6\n")
    path = write_study(tmp_path / "t.toml", '[table]\npath = "m.csv"\n[characterise.bandwidth]\n')
    with pytest.raises(Valve2dError, match=r"m\.csv line 3, column h0: '0\.11 mm' is not a number \[m\]"):
        valve_set(load_study(path))
    (tmp_path / "m.csv").write_text("valve,h0,serial\nA,0.11e-3,1\n")
    with pytest.raises(Valve2dError, match=r"column 'serial' is not a parameter.*\[table\] ignore"):
        valve_set(load_study(path))


def test_cli_error_is_one_line_and_exit_2(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(BAD[0][0])
    assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("valve2d: error: ") and "sd = -1e-06 m" in err[0]
    assert not (tmp_path / "out").exists()       # refused before any work


# ---------------------------------------------------------------------------
# draws
# ---------------------------------------------------------------------------
DRAWS = """
    [study]
    seed = {seed}
    valves = {n}
    sampling = "{sampling}"
    [parameters.h0]
    distribution = "truncnormal"
    sd = 3e-6
    low = 0.106e-3
    high = 0.113e-3
    [parameters.J_g]
    distribution = "normal"
    sd_rel = 0.04
    [parameters.T_m]
    distribution = "lognormal"
    sd_log = 0.05
    [parameters.C_d]
    distribution = "uniform"
    tol_rel = 0.05
    [parameters.Z]
    distribution = "choice"
    values = [50, 100]
    weights = [3, 1]
    {extra}
    [characterise.bandwidth]
"""


def draws_study(tmp_path, seed=1, n=4000, sampling="random", extra=""):
    return load_study(write_study(tmp_path / f"d{seed}{sampling}{n}{len(extra)}.toml",
                                  DRAWS.format(seed=seed, n=n, sampling=sampling, extra=extra)))


def test_draws_follow_the_distributions(tmp_path):
    vs = valve_set(draws_study(tmp_path))
    x = vs.inputs
    n = len(vs)
    # truncnormal: inside the bounds, mean and sd of scipy's truncnorm
    a, b = (0.106e-3 - 0.11e-3) / 3e-6, (0.113e-3 - 0.11e-3) / 3e-6
    ref = stats.truncnorm(a, b, loc=0.11e-3, scale=3e-6)
    assert x["h0"].min() >= 0.106e-3 and x["h0"].max() <= 0.113e-3
    assert abs(x["h0"].mean() - ref.mean()) < 4 * ref.std() / math.sqrt(n)
    # normal with sd relative to the nominal mean
    assert abs(x["J_g"].mean() - PAPER.J_g) < 4 * 0.04 * PAPER.J_g / math.sqrt(n)
    assert x["J_g"].std() == pytest.approx(0.04 * PAPER.J_g, rel=0.05)
    # lognormal about the nominal median
    assert np.median(x["T_m"]) == pytest.approx(PAPER.T_m, rel=0.01)
    assert np.log(x["T_m"]).std() == pytest.approx(0.05, rel=0.05)
    # uniform within +-5 % of nominal, flat
    assert x["C_d"].min() >= 0.95 * PAPER.C_d and x["C_d"].max() <= 1.05 * PAPER.C_d
    assert stats.kstest(x["C_d"], stats.uniform(0.95 * PAPER.C_d, 0.1 * PAPER.C_d).cdf).pvalue > 1e-3
    # choice with weights 3:1, whole numbers into the valve's Z
    assert set(np.unique(x["Z"])) == {50.0, 100.0}
    assert np.mean(x["Z"] == 50) == pytest.approx(0.75, abs=0.03)
    assert {type(v.params.Z) for v in vs.valves} == {int}
    assert all(v.params.h0 == h for v, h in zip(vs.valves, x["h0"]))


def test_draws_are_reproducible_per_parameter(tmp_path):
    one = valve_set(draws_study(tmp_path, n=50))
    again = valve_set(draws_study(tmp_path, n=50))
    other_seed = valve_set(draws_study(tmp_path, seed=2, n=50))
    more = valve_set(draws_study(tmp_path, n=50, extra='[parameters.k_t]\ndistribution = "normal"\nsd_rel = 0.1'))
    assert [v.params for v in one.valves] == [v.params for v in again.valves]
    assert not np.array_equal(one.inputs["h0"], other_seed.inputs["h0"])
    for name in ("h0", "J_g", "T_m", "C_d", "Z"):    # a new parameter leaves the others' draws alone
        assert np.array_equal(one.inputs[name], more.inputs[name])
    longer = valve_set(draws_study(tmp_path, n=80))  # valve i does not depend on how many are drawn
    assert np.array_equal(longer.inputs["h0"][:50], one.inputs["h0"])


def test_latin_hypercube_has_one_valve_per_stratum(tmp_path):
    study = draws_study(tmp_path, n=64, sampling="latin-hypercube")
    u = probabilities(study, 64)
    for k in range(u.shape[1]):
        assert sorted(np.floor(u[:, k] * 64).astype(int)) == list(range(64))


def test_grid_times_table(tmp_path):
    (tmp_path / "m.csv").write_text("valve,h0,C_d,serial\nA1,0.108e-3,0.60,x\nA2,0.112e-3,0.62,y\n")
    path = write_study(tmp_path / "g.toml", """
        [table]
        path = "m.csv"
        ignore = ["serial"]
        [grid]
        p_s = [14e6, 21e6, 28e6]
        [fixed]
        T_m = 0.2
        [characterise.bandwidth]
    """)
    vs = valve_set(load_study(path))
    assert len(vs) == 6
    assert [v.label for v in vs.valves] == ["A1", "A2"] * 3
    assert [v.params.p_s for v in vs.valves] == [14e6, 14e6, 21e6, 21e6, 28e6, 28e6]
    assert [v.params.h0 for v in vs.valves] == [0.108e-3, 0.112e-3] * 3
    assert all(v.params.T_m == 0.2 for v in vs.valves)
    assert vs.sources == {"p_s": "grid", "h0": "table", "C_d": "table"}


# ---------------------------------------------------------------------------
# the bandwidth search against the bode sweep
# ---------------------------------------------------------------------------
def search_bandwidths(params, strokes):
    searches = [BandwidthSearch(params, (), a, "pwm", None, start_frequency(params, a)) for a in strokes]
    while True:
        batch = [(s, rm) for s in searches for rm in s.requests()]
        if not batch:
            return [s.result for s in searches]
        for (s, (_run, meta)), res in zip(batch, simulate_batch([rm[0] for _, rm in batch])):
            s.record(meta, res)


def test_bandwidth_search_agrees_with_the_bode_sweep():
    strokes = (0.25, 1.0)
    found = search_bandwidths(PAPER, strokes)
    bode = frequency.sweep(PAPER, (), strokes, progress=False)     # what `valve2d bode` runs
    for a, r in zip(strokes, found):
        f_bode = frequency.bandwidth(bode, a)[0]
        # about 1 % (measured: +0.9 % at 25 %, +0.4 % at 100 % stroke): the default sweep's
        # dwells are 20 % apart and it interpolates a curved gain linearly between them
        assert r.f_3db_hz == pytest.approx(f_bode, rel=0.012), (a, r, f_bode)
        assert r.dwells <= 8 and r.slips == 0 and r.note == ""
        # a dense sweep around the crossing (dwells 2 % apart) resolves it better than
        # the default 30-point grid: the search finds the same crossing to 0.3 %
        dense = frequency.sweep(PAPER, (), [a], np.geomspace(0.92 * f_bode, 1.08 * f_bode, 9), progress=False)
        assert r.f_3db_hz == pytest.approx(frequency.bandwidth(dense, a)[0], rel=0.003)


def drive(search, gain_db):
    """Run a search on a known gain curve instead of the simulator."""
    while True:
        planned = search.requests()
        if not planned:
            return search.result
        for _, (_, dwell) in planned:
            search.add(dwell.frequency_hz, gain_db(dwell.frequency_hz))


@pytest.mark.parametrize("corner_hz", [3.0, 68.0, 224.0, 700.0])
def test_bandwidth_search_finds_a_known_corner(corner_hz):
    """A first-order gain -10 log10(1 + (f/fc)^2) crosses -3 dB at fc (1 + 1e-3): the
    search must find it from a start 30 % off, to the resolution of its line fit."""
    exact = corner_hz * math.sqrt(10 ** 0.3 - 1.0)
    search = BandwidthSearch(PAPER, (), 0.25, "pwm", None, 1.3 * corner_hz)
    r = drive(search, lambda f: -10 * math.log10(1 + (f / corner_hz) ** 2))
    assert r.f_3db_hz == pytest.approx(exact, rel=1e-3) and r.note == ""
    assert r.dwells <= 12


def test_bandwidth_search_says_when_there_is_no_crossing():
    r = drive(BandwidthSearch(PAPER, (), 0.25, "pwm", None, 200.0), lambda f: -0.5)
    assert math.isnan(r.f_3db_hz) and r.note.startswith("gain above -3 dB up to 9")   # 0.95/(2T) = 950 Hz
    r = drive(BandwidthSearch(PAPER, (), 0.25, "pwm", None, 200.0), lambda f: -4.0)
    assert math.isnan(r.f_3db_hz) and r.note == "gain below -3 dB already at 1 Hz"


# ---------------------------------------------------------------------------
# running a study: backends, chunks, outputs
# ---------------------------------------------------------------------------
def read_results(path: Path):
    return pq.read_table(path) if path.suffix == ".parquet" else pacsv.read_csv(path)


def test_results_do_not_depend_on_chunks_and_csv_matches_parquet(tmp_path):
    study = load_study(small_study(tmp_path, valves=5, what="bandwidth", body="strokes = [1.0]", chunk=5))
    whole = run_study(study, out=tmp_path / "whole", progress=False)
    split = run_study(study, out=tmp_path / "split", chunk_size=2, output_format="csv", progress=False)
    a, b = read_results(whole.results), read_results(split.results)
    assert whole.chunks == 1 and split.chunks == 3
    for name in ("valve", "h0", "C_d", "bandwidth_100pct_hz", "bandwidth_100pct_dwells"):
        assert a.column(name).to_pylist() == b.column(name).to_pylist(), name
    bw = np.array(a.column("bandwidth_100pct_hz").to_pylist())
    assert np.all(np.isfinite(bw)) and np.all(np.abs(bw / 68.5 - 1) < 0.05)
    # the summary: figure, sensitivity table, Markdown
    png = whole.summary.figure.read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    rows = (tmp_path / "whole" / "sensitivity.csv").read_text().splitlines()
    assert rows[0] == "output,input,src,spearman,r2,valves" and len(rows) == 1 + 2
    assert "bandwidth_100pct_hz [Hz] | 5/5 |" in whole.summary.text


def test_sensitivities_of_a_known_linear_model():
    rng = np.random.default_rng(0)
    X = np.column_stack([rng.normal(0, 2.0, 400), rng.uniform(0, 1, 400), rng.normal(5, 1, 400)])
    y = 3.0 * X[:, 0] - 10.0 * X[:, 1] + 0.0 * X[:, 2]
    src, r2, rho = sensitivities(X, y)
    exact = np.array([3.0, -10.0, 0.0]) * X.std(axis=0) / y.std()     # SRC_j = b_j sd_j / sd_y
    assert np.allclose(src, exact, atol=1e-12) and r2 == pytest.approx(1.0, abs=1e-12)
    assert abs(rho[2]) < 0.15 and rho[0] > 0.7 and rho[1] < -0.4
    src, r2, rho = sensitivities(X[:, :1], np.exp(X[:, 0]))          # monotone, not linear
    assert rho[0] == pytest.approx(1.0) and r2 < 0.9


def test_local_and_ray_give_identical_results(tmp_path):
    pytest.importorskip("ray")
    study = load_study(small_study(tmp_path, valves=3, what="bandwidth", body="strokes = [0.25, 1.0]", chunk=1))
    local = run_study(study, out=tmp_path / "local", progress=False)
    remote = run_study(study, engine="ray", workers=2, out=tmp_path / "ray", progress=False)
    a, b = pq.read_table(local.results), pq.read_table(remote.results)
    assert a.equals(b)
    assert remote.engine == "ray" and len(remote.timings) == 3 and remote.setup_s > 0
    assert all(np.isfinite(a.column("bandwidth_25pct_hz").to_pylist()))


def test_sweep_joins_a_running_ray_cluster(tmp_path):
    ray = pytest.importorskip("ray")
    path = small_study(tmp_path, valves=2, chunk=1)
    local = run_study(load_study(path), out=tmp_path / "local", progress=False)
    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="warning")
    try:
        address = ray.get_runtime_context().gcs_address
        proc = subprocess.run([sys.executable, "-m", "valve2d.sim.cli", "sweep", str(path), "--engine", "ray",
                               "--address", address, "--out", str(tmp_path / "joined"), "--no-progress"],
                              check=False, capture_output=True, text=True, timeout=300)
    finally:
        ray.shutdown()
    assert proc.returncode == 0, proc.stderr
    assert pq.read_table(tmp_path / "joined" / "results.parquet").equals(pq.read_table(local.results))


def test_a_killed_run_resumes_from_its_parts(tmp_path):
    path = small_study(tmp_path, valves=8, what="bandwidth", body="strokes = [1.0]", chunk=1)
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "valve2d.sim.cli", "sweep", str(path), "--out", str(out),
                             "--no-progress"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    parts = out / "parts"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if parts.is_dir() and len(list(parts.glob("part-*.parquet"))) >= 2:
            break
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    written = sorted(parts.glob("part-*.parquet"))
    assert 2 <= len(written) < 8, proc.stderr.read().decode()
    assert not (out / "results.parquet").exists()
    before = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in written}
    (parts / ".part-00007.parquet.tmp-999").write_bytes(b"half a part")   # as if killed mid-write

    resumed = run_study(load_study(path), out=out, progress=False)
    assert resumed.skipped == len(written) and len(resumed.timings) == 8 - len(written)
    for p in written:   # the earlier parts are untouched
        assert (p.stat().st_mtime_ns, p.read_bytes()) == before[p.name]
    assert not list(parts.glob(".*tmp*"))
    fresh = run_study(load_study(path), out=tmp_path / "fresh", progress=False)
    assert pq.read_table(resumed.results).equals(pq.read_table(fresh.results))

    again = run_study(load_study(path), out=out, progress=False)    # nothing left to do
    assert again.skipped == 8 and not again.timings
    changed = small_study(tmp_path, valves=9, what="bandwidth", body="strokes = [1.0]", chunk=1, name="s2.toml")
    with pytest.raises(Valve2dError, match="holds the results of another study.*--restart"):
        run_study(load_study(changed), out=out, progress=False)


def test_cli_end_to_end(tmp_path, capsys):
    path = small_study(tmp_path, valves=3)
    rc = main(["sweep", str(path), "--out", str(tmp_path / "o"), "--format", "csv", "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "| bode_25pct_150hz_gain_db [dB] | 3/3 |" in out and "wrote " in out
    with (tmp_path / "o" / "results.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3 and [r["failure"] for r in rows] == [""] * 3
    gain = np.array([float(r["bode_25pct_150hz_gain_db"]) for r in rows])
    ref = frequency.sweep(PAPER, (), [0.25], [150.0], progress=False).gain_db[0]
    assert np.all(np.abs(gain - ref) < 0.5)      # near the nominal valve's own dwell


def test_a_valve_that_blows_up_is_isolated(tmp_path, monkeypatch):
    study = load_study(small_study(tmp_path, valves=4, chunk=4))
    vs = valve_set(study)
    doomed = vs.valves[2].params
    real = characterise_module.simulate_batch

    def flaky(runs, nthread=None, progress=None):
        if any(r.params == doomed for r in runs):
            raise NumericalInstability("numerically unstable run: the state blew up at t = 0.01 s")
        return real(runs, nthread=nthread)

    monkeypatch.setattr(characterise_module, "simulate_batch", flaky)
    cols = characterise_module.characterise_valves(study.characterisation, vs.valves)
    assert cols["failure"][2].startswith("numerically unstable run")
    assert math.isnan(cols["bode_25pct_150hz_gain_db"][2])
    others = [i for i in range(4) if i != 2]
    assert all(cols["failure"][i] == "" and math.isfinite(cols["bode_25pct_150hz_gain_db"][i]) for i in others)
    monkeypatch.setattr(characterise_module, "simulate_batch", real)
    alone = characterise_module.characterise_valves(study.characterisation, [vs.valves[0]])
    assert alone["bode_25pct_150hz_gain_db"][0] == cols["bode_25pct_150hz_gain_db"][0]


# ---------------------------------------------------------------------------
# step loss and diagnosis per valve
# ---------------------------------------------------------------------------
def test_step_loss_boundary_per_rate_factor(tmp_path):
    path = write_study(tmp_path / "sl.toml", """
        [grid]
        theta_v = [0.015708, 0.031416]
        [characterise.step_loss]
        amplitudes = [0.5, 1.0]
        frequencies_hz = [150]
        rate_factors = [1]
    """)
    run = run_study(load_study(path), out=tmp_path / "o", progress=False)
    t = pq.read_table(run.results)
    # the default rate limit (31 rad/s) is below the simulated step-loss boundary
    # (50.6 rad/s, README); twice it (63 rad/s) loses teeth at full stroke
    assert math.isnan(t.column("steploss_rate1_min_slip_frac")[0].as_py())
    assert t.column("steploss_rate1_min_slip_frac")[1].as_py() in (0.5, 1.0)


FS_HZ = 20000.0


def make_rig(path: Path, params, seed=0) -> Path:
    """A small rig campaign of a valve with `params`; sidecars say the nominal PAPER."""
    path.mkdir(parents=True)
    plan = [("sine_a025_f080", Sine(0.25 * PAPER.full_stroke, 80.0), 0.06),
            ("sine_a050_f200", Sine(0.5 * PAPER.full_stroke, 200.0), 0.04),
            ("step_a050", Step(0.5 * PAPER.full_stroke, 0.00525), 0.04)]
    rng = np.random.default_rng(seed)
    sigma = {"theta": 0.003 * PAPER.full_stroke, "x": 0.003 * PAPER.screw_lead * PAPER.full_stroke}
    for (name, cmd, dur), r in zip(plan, simulate_batch([Run(c, d, params) for _, c, d in plan])):
        t = np.arange(int(dur * FS_HZ) + 1) / FS_HZ
        cols = {"t": t, "u": cmd(t),
                "theta": np.interp(t, r.t, r.theta) + rng.normal(0, sigma["theta"], t.shape),
                "x": np.interp(t, r.t, r.x) + rng.normal(0, sigma["x"], t.shape)}
        write_recording(path / f"{name}.csv", cols, {"experiment": "digital", "params": PAPER.to_dict()})
    return path


def test_diagnosis_takes_each_valve_as_its_nominal_belief(tmp_path):
    make_rig(tmp_path / "rigs" / "R1", PAPER.replace(h0=0.09e-3))
    (tmp_path / "measured.csv").write_text("valve,h0,recordings\nright,0.09e-3,rigs/R1\nwrong,0.11e-3,rigs/R1\n")
    path = write_study(tmp_path / "diag.toml", """
        [table]
        path = "measured.csv"
        [characterise.diagnosis]
        quick = true
    """)
    run = run_study(load_study(path), out=tmp_path / "o", progress=False)
    t = pq.read_table(run.results)
    verdict = t.column("diagnosis_verdict").to_pylist()
    assert verdict[0] == "no_mismatch"
    assert verdict[1] != "no_mismatch"      # the sidecars' h0 is the wrong one; the study's is used
    assert "h0=9.0" in t.column("diagnosis_recalibrated")[1].as_py()
    doc = json.loads(t.column("diagnosis_json")[0].as_py())
    assert doc["verdict"] == "no_mismatch" and "timing" not in doc
    missing = write_study(tmp_path / "nodiag.toml", """
        [characterise.diagnosis]
        recordings = "rigs/{index}"
        [grid]
        h0 = [0.09e-3, 0.1e-3]
    """)
    with pytest.raises(Valve2dError, match=r"valve 0: recordings: .*rigs/0: not a directory"):
        run_study(load_study(missing), out=tmp_path / "o2", progress=False)


def test_example_studies_are_valid():
    for path in sorted((REPO / "docs" / "studies").glob("*.toml")):
        vs = valve_set(load_study(path))
        assert len(vs) >= 1
