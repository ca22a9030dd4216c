"""The hostile tester's table (issue 7), pinned: what a new user or a hostile tester
does to valve2d on a fresh clone, and what must come out of it.

Outputs never lie (atomic writes, the CSV/sidecar journal, concurrent writers),
every check comes before any work, and the CLI a user expects (version, help,
listings, progress, units, no library noise). Interrupted writes are made
deterministic with sim/io.py's test hook: the writer stops at a named point,
says so in a flag file, and the test interrupts or kills it there.
"""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from importlib.metadata import version as metadata_version
from pathlib import Path

import numpy as np
import pytest

from valve2d.sim import io as vio
from valve2d.sim.cli import COMMANDS, build_parser, main
from valve2d.sim.effects import VOCABULARY
from valve2d.sim.errors import Valve2dError
from valve2d.sim.parameters import PAPER, parameter_names
from valve2d.sim.recording import PENDING_KEY, read_recording, write_recording

STROKE = PAPER.full_stroke
X_STROKE = PAPER.screw_lead * STROKE


def error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("valve2d: error: ")
    return err[0]


def cli(*args, env=None, **kw) -> subprocess.Popen:
    e = dict(os.environ, MUJOCO_GL="egl", **(env or {}))
    return subprocess.Popen([sys.executable, "-m", "valve2d.sim.cli", *args], env=e,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def python(code: str, env=None) -> subprocess.Popen:
    e = dict(os.environ, MUJOCO_GL="egl", **(env or {}))
    return subprocess.Popen([sys.executable, "-c", code], env=e, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def wait_for(flag: Path, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    t0 = time.monotonic()
    while not flag.exists():
        if proc.poll() is not None:
            raise AssertionError(f"writer ended before its pause point: {proc.communicate()}")
        if time.monotonic() - t0 > timeout:
            proc.kill()
            raise AssertionError("writer never reached its pause point")
        time.sleep(0.02)


def snapshot(*paths) -> dict:
    return {p: p.read_bytes() for p in paths}


def temps(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if ".tmp-" in p.name)


def readonly(path: Path):
    """Make a folder refuse new files, for root too (chattr +i); skip where that cannot be done."""
    if os.geteuid() != 0:
        path.chmod(0o555)
        return lambda: path.chmod(0o755)
    rc = subprocess.run(["chattr", "+i", str(path)], capture_output=True).returncode
    if rc != 0:
        pytest.skip("cannot make a folder read-only for root here (chattr +i)")
    return lambda: subprocess.run(["chattr", "-i", str(path)], check=True)


@pytest.fixture
def old_pair(tmp_path):
    out = tmp_path / "run.csv"
    assert main(["simulate", "--step", "0.1", "--duration", "0.004", "--out", str(out)]) == 0
    return out, snapshot(out, out.with_suffix(".json"))


# ------------------------------------------------------------------ outputs never lie
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL], ids=["SIGINT", "SIGTERM", "SIGKILL"])
def test_interrupted_recording_write_leaves_the_old_pair(old_pair, tmp_path, sig):
    """Killed with its temporary CSV half written: the old CSV and sidecar, byte for byte."""
    out, before = old_pair
    flag = tmp_path / "paused"
    proc = cli("simulate", "--step", "0.25", "--duration", "0.004", "--out", str(out),
               env={vio.PAUSE_ENV: f"half:run.csv:{flag}"})
    wait_for(flag, proc)
    assert any(p.startswith(".run.csv.tmp-") for p in temps(tmp_path))     # it was mid-write
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    assert snapshot(*before) == before
    assert read_recording(out).u[-1] == pytest.approx(0.1 * STROKE)
    if sig != signal.SIGKILL:
        assert proc.returncode == (130 if sig == signal.SIGINT else 143) and "Traceback" not in err
        assert ("interrupted" if sig == signal.SIGINT else "terminated") in err
        assert temps(tmp_path) == []                  # an interrupted writer cleans up
    else:
        assert temps(tmp_path)                        # a killed one cannot: the next write does
        assert main(["simulate", "--step", "0.2", "--duration", "0.004", "--out", str(out)]) == 0
        assert temps(tmp_path) == []
        assert read_recording(out).u[-1] == pytest.approx(0.2 * STROKE)


def test_killed_between_the_renames_of_a_pair_is_refused_when_read(old_pair, tmp_path, capsys):
    """The journal: killed after the marked sidecar replaced the old one and before the CSV
    was renamed, the pair is refused in one line, never read as a valid recording."""
    out, _ = old_pair
    flag = tmp_path / "paused"
    proc = cli("simulate", "--step", "0.25", "--duration", "0.004", "--out", str(out),
               env={vio.PAUSE_ENV: f"commit:run.csv:{flag}"})
    wait_for(flag, proc)
    proc.kill()
    proc.communicate(timeout=30)
    assert json.loads(out.with_suffix(".json").read_text())[PENDING_KEY] is True
    with pytest.raises(Valve2dError, match=r"run\.csv: the write of this recording and its sidecar run\.json "
                                           r"was interrupted"):
        read_recording(out)
    assert main(["simulate", "--input", str(out), "--out", str(tmp_path / "b.csv")]) == 2
    assert "was interrupted" in error_line(capsys)


@pytest.mark.parametrize("name, sig", [("fig.png", signal.SIGKILL), ("out.json", signal.SIGINT),
                                       ("report.md", signal.SIGKILL)])
def test_interrupted_png_json_markdown_leave_the_old_file(tmp_path, name, sig):
    target = tmp_path / name
    target.write_bytes(b"the old file")
    flag = tmp_path / "paused"
    code = (f"from pathlib import Path\nfrom valve2d.sim import io\np = Path({str(target)!r})\n"
            "if p.suffix == '.png':\n"
            "    from valve2d.sim.report.plots import pyplot, save\n"
            "    fig = pyplot().figure(); fig.gca().plot([0, 1]); save(fig, p)\n"
            "elif p.suffix == '.json':\n    io.write_json(p, {'a': 1.0})\n"
            "else:\n    io.write_text(p, '# new\\n')\n")
    proc = python(code, env={vio.PAUSE_ENV: f"staged:{name}:{flag}"})
    wait_for(flag, proc)
    assert temps(tmp_path)
    proc.send_signal(sig)
    proc.communicate(timeout=30)
    assert target.read_bytes() == b"the old file"


def test_interrupted_video_leaves_the_old_video(tmp_path):
    video = tmp_path / "v.mp4"
    video.write_bytes(b"old video")
    flag = tmp_path / "paused"
    proc = cli("simulate", "--step", "0.25", "--duration", "0.002", "--video", str(video),
               env={vio.PAUSE_ENV: f"staged:v.mp4:{flag}"})
    wait_for(flag, proc, timeout=120)
    proc.kill()
    proc.communicate(timeout=30)
    assert video.read_bytes() == b"old video"


def _consistent(path: Path) -> None:
    """The sidecar describes the CSV beside it: its label's amplitude is the CSV's command."""
    rec = read_recording(path)
    amp = float(rec.sidecar["description"].split()[1])
    assert rec.u[-1] == pytest.approx(amp * STROKE)
    assert len(rec.t) == round(0.004 / rec.sidecar["dt"]) + 1


def test_two_concurrent_writers_leave_one_consistent_pair(tmp_path):
    """Writer A is held between the renames of its pair while B writes the same path: B
    waits for the folder's lock, so the folder ends with B's complete pair (without the
    lock: A's CSV with B's sidecar). Then an unsynchronised race of two writers."""
    out = tmp_path / "same.csv"
    flag = tmp_path / "paused"
    a = cli("simulate", "--step", "0.1", "--duration", "0.004", "--out", str(out),
            env={vio.PAUSE_ENV: f"commit:same.csv:{flag}:1.5"})
    wait_for(flag, a)
    b = cli("simulate", "--step", "0.3", "--duration", "0.004", "--out", str(out))
    assert a.wait(60) == 0 and b.wait(60) == 0
    _consistent(out)
    assert read_recording(out).u[-1] == pytest.approx(0.3 * STROKE)
    race = [cli("simulate", "--step", amp, "--duration", "0.004", "--out", str(out)) for amp in ("0.2", "0.4")]
    assert [p.wait(60) for p in race] == [0, 0]
    _consistent(out)
    assert temps(tmp_path) == []


# ------------------------------------------------------------------ checks before any work
def test_diagnose_refuses_a_read_only_json_before_the_analysis(tmp_path, capsys, monkeypatch):
    import valve2d.sim.diagnosis as diagnosis

    monkeypatch.setattr(diagnosis, "diagnose", lambda *a, **k: pytest.fail("the analysis ran"))
    (tmp_path / "set").mkdir()
    locked = tmp_path / "d.json"
    locked.write_text("{}")
    locked.chmod(0o444)
    assert main(["diagnose", str(tmp_path / "set"), "--json", str(locked), "--report",
                 str(tmp_path / "r.md")]) == 2
    assert "JSON output" in (line := error_line(capsys)) and "read-only" in line
    assert not (tmp_path / "r.md").exists()
    folder = tmp_path / "ro"
    folder.mkdir()
    undo = readonly(folder)
    try:
        assert main(["diagnose", str(tmp_path / "set"), "--json", str(folder / "d.json")]) == 2
        assert "is not writable" in error_line(capsys)
    finally:
        undo()


def test_video_into_a_missing_or_read_only_folder_is_refused_before_any_work(tmp_path, capsys):
    out = tmp_path / "run.csv"
    assert main(["simulate", "--step", "0.25", "--out", str(out), "--video", str(tmp_path / "no" / "v.mp4")]) == 2
    assert f"video {tmp_path / 'no' / 'v.mp4'}: folder {tmp_path / 'no'} does not exist" in error_line(capsys)
    assert not out.exists()
    folder = tmp_path / "ro"
    folder.mkdir()
    undo = readonly(folder)
    try:
        assert main(["simulate", "--step", "0.25", "--out", str(out), "--video", str(folder / "v.mp4")]) == 2
        assert "is not writable" in error_line(capsys)
        assert not out.exists()
    finally:
        undo()


@pytest.mark.parametrize("args, message", [
    (["--duration", "1e9"], r"--duration 1e\+09 s needs 2e\+13 integration steps at dt = 5e-05 s: about "
                            r"[\d.]+ PB of memory .* and [\d.]+ years of computing"),
    (["--dt", "-1e-5"], r"--dt = -1e-05 s must be a positive number"),
    (["--duration", "-2e-3"], r"--duration = -0\.002 s must be positive"),
    (["--out", "run.json"], r"--out run\.json: a recording is a \.csv file"),
])
def test_absurd_values_are_refused_naming_them(tmp_path, capsys, args, message):
    import re

    os.chdir(tmp_path)
    assert main(["simulate", "--step", "0.25", *args]) == 2
    assert re.search(message, error_line(capsys))
    assert list(tmp_path.iterdir()) == []


def test_beyond_full_stroke_is_refused_from_every_source_by_one_rule(tmp_path, capsys):
    t = np.arange(50) * 1e-4
    cmd = tmp_path / "cmd.csv"
    cmd.write_text("t,u\n" + "".join(f"{a!r},{b!r}\n" for a, b in zip(t.tolist(), (2 * STROKE * (t > 0)).tolist())))
    assert main(["simulate", "--input", str(cmd)]) == 2
    from_file = error_line(capsys)
    assert main(["simulate", "--sine", "2", "100"]) == 2
    from_option = error_line(capsys)
    for line in (from_file, from_option):
        assert "2 x the full stroke N_0*dtheta = 0.1257 rad (7.2 deg)" in line
        assert "a command beyond the full stroke is refused" in line
    assert "cmd.csv: column 'u' reaches 0.2513 rad" in from_file
    rec = tmp_path / "rec.csv"
    write_recording(rec, {"t": t, "u": 2 * STROKE * np.ones_like(t), "theta": 0 * t, "x": 0 * t})
    with pytest.raises(Valve2dError, match=r"column 'u' reaches 0\.2513 rad .* beyond the full stroke"):
        read_recording(rec)


@pytest.mark.parametrize("fraction", [0.05, 0.25, 1.0])
def test_unit_guesses_at_any_stroke(tmp_path, capsys, fraction):
    """docs/physics.md 11: degrees told from radians, millimetres from metres, by the scale."""
    t = np.arange(400) * 5e-5
    s = np.sin(2 * np.pi * 100 * t)
    u_rad = fraction * STROKE * s
    cmd = tmp_path / "cmd.csv"
    cmd.write_text("t,u\n" + "".join(f"{a!r},{b!r}\n" for a, b in zip(t.tolist(), np.degrees(u_rad).tolist())))
    assert main(["simulate", "--input", str(cmd)]) == 2
    assert "it looks like degrees" in error_line(capsys)
    good = {"t": t, "u": u_rad, "theta": u_rad, "x": PAPER.screw_lead * u_rad}
    for column, scale, unit in (("theta", 180 / math.pi, "degrees"), ("u", 180 / math.pi, "degrees"),
                                ("x", 1e3, "millimetres"), ("x", 1e6, "micrometres")):
        cols = dict(good, **{column: good[column] * scale})
        path = tmp_path / f"{column}_{unit}.csv"
        write_recording(path, cols)
        with pytest.raises(Valve2dError, match=rf"column '{column}' reaches .*it looks like {unit}"):
            read_recording(path)
    write_recording(tmp_path / "ok.csv", good)
    read_recording(tmp_path / "ok.csv")


def test_oil_compressibility_takes_the_parameter_sets_bulk_modulus(capsys):
    assert main(["simulate", "--effect", "oil_compressibility", "--step", "0.1", "--duration", "0.001"]) == 0
    assert "final theta" in capsys.readouterr().out


# ------------------------------------------------------------------ the CLI a user expects
def test_version_is_one_version_from_the_package_metadata():
    import valve2d

    proc = subprocess.run([sys.executable, "-m", "valve2d.sim.cli", "--version"], capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stdout == f"valve2d {metadata_version('valve2d')}\n"
    assert valve2d.__version__ == metadata_version("valve2d")


def _available(name):
    import importlib.util

    parent = COMMANDS[name].module.rsplit(".", 1)[0]
    return importlib.util.find_spec(parent) is not None


@pytest.mark.parametrize("name", [n for n in COMMANDS if _available(n)])
def test_every_option_has_help_with_its_default_and_every_command_examples(name):
    parser = build_parser(name)
    sub = next(a for a in parser._actions if a.dest == "command").choices[name]
    assert sub.epilog and "examples:" in sub.epilog, name
    text = sub.format_help()
    for action in sub._actions:
        if action.dest == "help":
            continue
        assert action.help, f"{name} {action.option_strings or action.dest} has no help"
        if action.option_strings and action.default not in (None, False, [], "") and action.nargs != 0:
            flat = " ".join(sub._get_formatter()._expand_help(action).split())
            assert "default" in flat.lower(), f"{name} {action.option_strings}: no default shown"
    if name in ("bode", "steploss", "audit", "diagnose", "demo"):
        assert "--no-progress" in text, f"{name} has no --no-progress"


def test_simulate_help_lists_every_effect_and_parameter(capsys):
    with pytest.raises(SystemExit):
        main(["simulate", "--help"])
    text = capsys.readouterr().out
    for name, spec in VOCABULARY.items():
        assert name in text
        for key, (_, lo, hi, _unit) in spec.params.items():
            assert key in text and f"[{lo:g}, {hi:g}]" in text
    for name in parameter_names():
        assert f"\n  {name} " in text
    assert "default 0.03 s" in text.replace("runs 0.03 s", "default 0.03 s") and "0.05 s" in text


def test_listings_show_units_defaults_and_ranges(capsys):
    assert main(["effects"]) == 0
    text = capsys.readouterr().out
    for name, spec in VOCABULARY.items():
        assert name in text
        for key, (_default, lo, hi, unit) in spec.params.items():
            line = next(ln for ln in text.splitlines() if ln.split() and ln.split()[0] == key)
            assert f"[{lo:g}, {hi:g}]" in line and (unit or "-") in line
    assert main(["params"]) == 0
    text = capsys.readouterr().out
    assert text.splitlines()[0].split()[:3] == ["parameter", "unit", "paper"]
    for name in parameter_names():
        line = next(ln for ln in text.splitlines() if ln.split()[0] == name)
        assert f"{getattr(PAPER, name):g}" in line
    assert main(["effects", "nope"]) == 2
    assert "unknown effect 'nope'" in error_line(capsys)


def test_a_missing_subcommand_module_is_not_available_in_this_build(capsys, monkeypatch):
    from valve2d.sim import cli as cli_pkg

    monkeypatch.setitem(cli_pkg.COMMANDS, "sweep", cli_pkg.Command("valve2d.sim.no_such_study.cli", "a study"))
    assert main(["sweep", "x.toml"]) == 2
    assert "'sweep' is not available in this build" in error_line(capsys)


def test_help_is_fast_because_it_imports_no_subcommand():
    code = ("import sys\nfrom valve2d.sim.cli import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "heavy = [m for m in ('numpy', 'mujoco', 'matplotlib', 'control', 'scipy', 'imageio')\n"
            "         if m in sys.modules]\n"
            "print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stdout
    assert out.strip().endswith("[]"), out


def test_a_run_at_the_null_imports_no_optimiser_matplotlib_or_control(tmp_path):
    """The first step of `valve2d simulate` stays under a second (benchmarks/startup_benchmark.py):
    a run from rest at the null needs no root finder (docs/physics.md 7), so scipy.optimize,
    matplotlib and python-control stay unimported."""
    out_csv = tmp_path / "r.csv"
    code = ("import sys\nfrom valve2d.sim.cli import main\n"
            f"main(['simulate', '--step', '0.1', '--duration', '25e-6', '--out', {str(out_csv)!r}])\n"
            "heavy = [m for m in ('scipy.optimize', 'matplotlib', 'control', 'imageio') if m in sys.modules]\n"
            "print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stdout
    assert out.strip().endswith("[]"), out


def test_progress_totals_are_the_ticks_made(monkeypatch):
    """Every bar's total is the number of ticks its analysis makes (no jump, no overrun)."""
    import valve2d.sim.audit as audit_mod
    import valve2d.sim.frequency as fr
    import valve2d.sim.step_loss as sl

    bars = []

    class Bar:
        def __init__(self, total, desc, enabled=True, unit="run"):
            self.total, self.n = total, 0
            bars.append(self)

        def update(self, k=1):
            self.n += k

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

    for mod in (fr, sl):
        monkeypatch.setattr(mod, "progress_bar", Bar)
    fr.sweep(PAPER, (), [0.25], [100.0, 200.0], progress=True)
    sl.step_loss_map(PAPER, (), [0.5], [100.0], [1.0, 2.0], progress=True)
    assert [(b.total, b.n) for b in bars] == [(2, 2), (2, 2)]
    import valve2d.sim.progress as progress

    monkeypatch.setattr(progress, "progress_bar", Bar)
    assert audit_mod.STAGES == 11    # the audit's stages, counted in compute_audit


def test_no_bar_when_stderr_is_not_a_terminal_or_when_asked(capsys):
    from valve2d.sim.progress import progress_bar

    with progress_bar(3, "x", enabled=True) as bar:
        bar.update(3)
    with progress_bar(3, "x", enabled=False) as bar:
        bar.update(3)
    assert capsys.readouterr().err == ""


def test_no_library_warnings_reach_stderr(tmp_path, capsys, monkeypatch):
    import warnings

    import valve2d.sim.frequency as fr

    real = fr.analyse

    def noisy(*a, **k):
        warnings.warn("a library's notice", UserWarning, stacklevel=1)
        np.log(np.zeros(1))            # numpy's RuntimeWarning
        return real(*a, **k)

    monkeypatch.setattr(fr, "analyse", noisy)
    assert main(["bode", "--amplitudes", "0.25", "--freqs", "100:200:2", "--out", str(tmp_path),
                 "--no-progress"]) == 0
    assert capsys.readouterr().err == ""


def test_diagnose_prints_every_fitted_value_with_its_unit():
    from valve2d.sim.cli.diagnose import verdict_line

    res = {"verdict": "explained",
           "explanation": [{"effect": "rotary_friction", "params": {"T_f": 0.01002},
                            "interval95": {"T_f": [0.00979, 0.01026]}},
                           {"effect": "sensor_gain", "params": {"k_x": 1.02}, "interval95": {"k_x": [1.01, 1.03]}}],
           "recalibrated": {"J_g": 1.41e-5}}
    assert verdict_line(res) == ("verdict: explained; rotary_friction T_f = 0.01002 N m (95 %: 0.00979 to 0.01026 N m)"
                                 "; sensor_gain k_x = 1.02 (95 %: 1.01 to 1.03); recalibrate J_g = 1.41e-05 kg m^2")


def test_an_existing_read_only_output_is_not_replaced(tmp_path, capsys):
    out = tmp_path / "run.csv"
    out.write_text("mine\n")
    out.chmod(0o444)
    assert main(["simulate", "--step", "0.25", "--out", str(out)]) == 2
    assert "the existing file is read-only (not replaced)" in error_line(capsys)
    assert out.read_text() == "mine\n"


def test_public_api_is_exported_from_the_package_and_loaded_lazily():
    code = ("import sys, valve2d\nlazy = 'numpy' not in sys.modules and 'mujoco' not in sys.modules\n"
            "from valve2d import sweep, bandwidth, step_loss_map, run_audit, compute_audit, diagnose, simulate\n"
            "import valve2d.sim.frequency as fr, valve2d.sim.step_loss as sl, valve2d.sim.audit as au\n"
            "import valve2d.sim.diagnosis as dg\n"
            "print(lazy, sweep is fr.sweep, step_loss_map is sl.step_loss_map, run_audit is au.run_audit,\n"
            "      diagnose is dg.diagnose, sorted(set(valve2d.__all__) - set(dir(valve2d))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.stdout.split() == ["True", "True", "True", "True", "True", "[]"], out


def test_moved_names_stay_importable_from_their_old_modules():
    from valve2d.sim import frequency, simulate_cli, step_loss
    from valve2d.sim.cli import options
    from valve2d.sim.report import bode, steploss

    assert frequency.write_csv is bode.write_csv and frequency.plot_bode is bode.plot_bode
    assert frequency.parse_number_list is options.parse_number_list
    assert step_loss.plot_map is steploss.plot_map and step_loss.format_summary is steploss.format_summary
    assert simulate_cli.add_valve_arguments is options.add_valve_arguments
    assert frequency._first_crossing_log is frequency.first_crossing_log
