"""`valve2d simulate` and recordings: outputs, and one-line errors for bad input."""
import json
import subprocess
import sys

import numpy as np
import pytest

from valve2d.sim.cli import main
from valve2d.sim.model import DEFAULT_TIMESTEP_S
from valve2d.sim.recording import read_recording


def run_cli(*args):
    return main([*args])


def error_line(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("valve2d: error: ")
    return err[0]


def write_csv(path, text):
    path.write_text(text)
    return str(path)


def test_simulate_writes_recording_and_sidecar(tmp_path, capsys):
    out = tmp_path / "run.csv"
    assert run_cli("simulate", "--sine", "0.25", "150", "--duration", "0.02", "--out", str(out)) == 0
    rec = read_recording(out)
    assert rec.experiment == "digital"
    assert np.isclose(rec.t[1] - rec.t[0], DEFAULT_TIMESTEP_S)
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["params"]["J_g"] == 1.5e-6 and side["slips"] == 0
    for col in ("field_angle", "rotor_angle", "chamber_pressure", "slips", "command_angle"):
        assert col in rec.extra
    # the chamber sits near p_s/2 around the null
    assert abs(np.median(rec.extra["chamber_pressure"]) - 10.5e6) < 2e6


def test_replaying_a_recording_reproduces_it(tmp_path):
    first = tmp_path / "a.csv"
    second = tmp_path / "b.csv"
    assert run_cli("simulate", "--step", "0.25", "--duration", "0.01", "--out", str(first)) == 0
    assert run_cli("simulate", "--input", str(first), "--out", str(second)) == 0
    a, b = read_recording(first), read_recording(second)
    # the command is replayed by interpolation of the sampled u; the step edge at t = 0 is kept
    assert np.allclose(a.x, b.x, atol=1e-3 * np.abs(a.x).max())


def test_valve_experiment_and_param_file(tmp_path):
    params = tmp_path / "rig.toml"
    params.write_text("h0 = 0.06e-3\n")
    out = tmp_path / "v.csv"
    assert run_cli("simulate", "--experiment", "valve", "--sine", "0.1", "100", "--duration", "0.02",
                   "--params", str(params), "--out", str(out)) == 0
    rec = read_recording(out)
    assert rec.experiment == "valve" and rec.u is None
    assert json.loads(out.with_suffix(".json").read_text())["params"]["h0"] == 0.06e-3


@pytest.mark.parametrize("content, message", [
    ("", "empty file"),
    ("t,u\n", "no data rows"),
    ("t,v\n0,0\n1e-3,0\n", "missing column 'u'"),
    ("t,u\n0,0\n1e-3,nan\n2e-3,0\n", "column 'u' has a non-finite value"),
    ("t,u\n0,0\n1e-3,0\n1e-3,0\n", "column 't' is not strictly increasing at row 4"),
    ("t,u\n0,0\n1e-3,abc\n", "row 3, column 'u': 'abc' is not a number"),
    ("t,u\n0,0\n1e-3,5\n", "looks like degrees"),
])
def test_bad_command_file(tmp_path, capsys, content, message):
    path = write_csv(tmp_path / "cmd.csv", content)
    assert run_cli("simulate", "--input", path) == 2
    line = error_line(capsys)
    assert message in line and "cmd.csv" in line


@pytest.mark.parametrize("args, message", [
    (["--set", "J_q=1"], "unknown parameter 'J_q'"),
    (["--set", "J_g=-1"], "J_g = -1 kg m^2 is outside its physical range"),
    (["--set", "Z=2.5"], "Z = '2.5' must be an integer"),
    (["--set", "h0=abc"], "h0 = 'abc' is not a number"),
    (["--effect", "magic:a=1"], "unknown effect 'magic'"),
    (["--effect", "rotary_friction"], "effect rotary_friction needs T_f"),
    (["--effect", "rotary_friction:T_x=1"], "unknown parameter 'T_x'"),
    (["--effect", "rotary_friction:T_f=-1"], "T_f = -1 N m is outside its physical range"),
    # the oil column at 3e8 Pa needs dt < 13 us (the coupling's torsion, Gautschi-integrated, no limit)
    (["--dt", "2e-4", "--effect", "oil_compressibility:bulk_modulus=3e8"], "is too large to be stable"),
    (["--dt", "-1"], "must be a positive number"),
    (["--param-set", "nope"], "invalid choice"),
])
def test_bad_valve_arguments(capsys, args, message):
    assert run_cli("simulate", "--step", "0.25", "--duration", "0.005", *args) == 2
    assert message in error_line(capsys)


@pytest.mark.parametrize("args, message", [
    (["--sine", "0.25", "1000"], "Nyquist limit"),
    (["--sine", "0.25", "-5"], "must be positive"),
    (["--sine", "1.5", "10"], "is 1.5 x the full stroke N_0*dtheta = 0.1257 rad (7.2 deg)"),
    (["--step", "0"], "must be a non-zero fraction of the full stroke"),
    (["--step", "0.25", "--duration", "0"], "must be positive"),
])
def test_bad_command_arguments(capsys, args, message):
    assert run_cli("simulate", *args) == 2
    assert message in error_line(capsys)


def test_bad_parameter_files(tmp_path, capsys):
    bad = tmp_path / "p.toml"
    bad.write_text("h0 = [1,\n")
    assert run_cli("simulate", "--step", "0.1", "--params", str(bad)) == 2
    assert "not valid TOML" in error_line(capsys)
    unknown = tmp_path / "p.json"
    unknown.write_text(json.dumps({"params": {"hh0": 1}}))
    assert run_cli("simulate", "--step", "0.1", "--params", str(unknown)) == 2
    assert "unknown parameter 'hh0'" in error_line(capsys)
    assert run_cli("simulate", "--step", "0.1", "--params", str(tmp_path / "missing.toml")) == 2
    assert "cannot read parameter file" in error_line(capsys)


def test_unwritable_output(capsys):
    assert run_cli("simulate", "--step", "0.1", "--duration", "0.002", "--out", "/proc/nope/x.csv") == 2
    assert "recording /proc/nope/x.csv: folder /proc/nope does not exist" in error_line(capsys)


def test_lost_steps_are_reported(tmp_path, capsys):
    # a rate limit 20x the paper's (theta_v/T = 36000 deg/s) drags the field away from the rotor
    out = tmp_path / "slip.csv"
    assert run_cli("simulate", "--step", "1.0", "--duration", "0.01", "--set", "theta_v=0.31416",
                   "--out", str(out)) == 0
    err = capsys.readouterr().err
    assert "lost synchronism" in err and "steps were lost" in err
    assert read_recording(out).extra["slips"][-1] >= 1


def test_console_script_no_traceback():
    proc = subprocess.run([sys.executable, "-m", "valve2d.sim.cli", "simulate", "--sine", "x", "1"],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and proc.stderr.count("\n") == 1
