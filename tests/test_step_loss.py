"""The step-loss map (sim/step_loss.py): the paper's bound (Eq. 21-23, printed and
corrected) and where the simulated stepper really loses steps."""
import math
import re

import numpy as np
import pytest

from valve2d.sim import step_loss as sl
from valve2d.sim.cli import main
from valve2d.sim.errors import Valve2dError
from valve2d.sim.parameters import PAPER, PAPER_AS_PRINTED
from valve2d.sim.simulate import Run, simulate_batch


def stepper(p):
    w_m = math.sqrt(p.T_m * p.Z / p.J_g)
    xi_m = (p.B_r + p.B_s) / (2 * math.sqrt(p.J_g * p.T_m * p.Z))
    return w_m, xi_m


# ---------------------------------------------------------------------------
# the bound itself
# ---------------------------------------------------------------------------
def test_eq13_constant_printed_is_the_corrected_one_times_2_pi():
    c = sl.eq13_constant("corrected")
    # the paper's own point: gain 0.701 of the lag 1/(tau s + 1) at lambda = 1.614
    assert 1 / math.sqrt(1 + (1.614 * c) ** 2) == pytest.approx(0.701, abs=1e-9)
    assert c == pytest.approx(0.630, abs=5e-4)
    # 3.88 is w tau = 1 at lambda = 1.614 with the 2 pi of lambda dropped
    assert sl.eq13_constant("printed") == pytest.approx(2 * math.pi / 1.614, rel=5e-3)


def test_eq23_as_printed_and_corrected():
    for p in (PAPER, PAPER_AS_PRINTED):
        w_m, xi_m = stepper(p)
        assert sl.eq23_rate_bound(p, "printed") == pytest.approx(7.76 * math.pi * xi_m * w_m / p.Z, rel=1e-12)
        ratio = sl.eq23_rate_bound(p, "printed") / sl.eq23_rate_bound(p, "corrected")
        assert ratio == pytest.approx(3.88 / 0.630, rel=1e-3)
    # the default set's tabulated rate theta_v/T = 31.4 rad/s is inside the corrected bound,
    # the printed J_g (1.5e-5) puts it outside (docs/physics.md section 5)
    rate = PAPER.theta_v / PAPER.T
    assert sl.eq23_rate_bound(PAPER, "corrected") == pytest.approx(67.9, abs=0.1) and rate < 67.9
    assert sl.eq23_rate_bound(PAPER_AS_PRINTED, "corrected") == pytest.approx(21.5, abs=0.1)
    with pytest.raises(Valve2dError, match="unknown version 'exact'"):
        sl.eq13_constant("exact")


@pytest.mark.parametrize("version", ["corrected", "printed"])
def test_eq22_critical_amplitude_solves_eq22_and_eq21_at_w_m(version):
    p = PAPER
    w_m, xi_m = stepper(p)
    c = sl.eq13_constant(version)
    bound = sl.eq23_rate_bound(p, version)
    assert sl.eq22_critical_amplitude(p, 0.99 * bound, version) == math.inf
    for rate in (1.2 * bound, 3 * bound, 30 * bound):
        a = sl.eq22_critical_amplitude(p, rate, version)
        tau = c * p.T * a / (rate * p.T)          # Eq. 13 with theta_v = rate * T
        lhs = a / math.sqrt(tau**2 * w_m**2 + 1) / (2 * xi_m)
        assert lhs == pytest.approx(math.pi / p.Z, rel=1e-9)
        # Eq. 21 at w = w_m is Eq. 22
        f_m = w_m / (2 * math.pi)
        assert sl.eq21_critical_amplitude(p, rate, [f_m], version)[0] == pytest.approx(a, rel=1e-9)
    # without a rate limit Eq. 22 leaves A0 < 2 xi_m pi / Z
    assert sl.eq22_critical_amplitude(p, 1e12, version) == pytest.approx(2 * xi_m * math.pi / p.Z, rel=1e-9)


# ---------------------------------------------------------------------------
# the simulation
# ---------------------------------------------------------------------------
class AcceleratingRamp:
    """u(t) = V (t - tau (1 - exp(-t/tau))): a command that accelerates smoothly to the rate V."""

    def __init__(self, rate, tau):
        self.rate, self.tau = rate, tau

    def __call__(self, t):
        t = np.asarray(t)
        return self.rate * (t - self.tau * (1 - np.exp(-t / self.tau)))


@pytest.mark.parametrize("mode", ["smooth", "pwm"])
def test_slew_limit_is_where_a_steady_ramp_loses_synchronism(mode):
    """In steady slew at V the rotor needs T_m sin(Z lag) = (B_r + B_s) V: no synchronous
    solution above V = T_m/(B_r + B_s) (70 rad/s for the default set)."""
    # fine sampling (the field moves 0.16 rad electrical per sample at V) and a long stroke
    p = PAPER.replace(T=50e-6, N_0=400)
    limit = sl.slew_limit(p)
    assert limit == pytest.approx(p.T_m / p.B_r) and limit == pytest.approx(70.0, abs=0.1)
    runs = [Run(AcceleratingRamp(k * limit, 0.02), 0.06, p, mode=mode) for k in (0.85, 1.15)]
    below, above = simulate_batch(runs)
    assert below.slip_count == 0
    assert above.slip_count > 0


@pytest.fixture(scope="module")
def small_map():
    return sl.step_loss_map(PAPER, amplitudes=(0.25, 0.55, 1.0), freqs_hz=(40.0, 120.0, 225.0, 370.0),
                            rate_factors=(1, 2), progress=False)


def test_tabulated_rate_keeps_the_default_valve_in_step(small_map):
    at_table = small_map.rate_factor == 1
    assert np.all(small_map.rate_limit[at_table] == pytest.approx(PAPER.theta_v / PAPER.T))
    assert small_map.slips[at_table].sum() == 0


def test_corrected_eq23_bound_is_not_sufficient(small_map):
    """At twice the tabulated rate (62.8 rad/s), still below the corrected Eq. 23 bound
    (67.9 rad/s) and the slew limit (70 rad/s), large fast sines lose steps every
    cycle: the bound's sinusoidal, linear analysis misses the triangle's reversals,
    the torque's peak at 90 deg electrical and the PWM's full-step jumps."""
    rate = 2 * PAPER.theta_v / PAPER.T
    assert rate < sl.eq23_rate_bound(PAPER, "corrected") < sl.eq23_rate_bound(PAPER, "printed")
    assert math.isinf(sl.eq22_critical_amplitude(PAPER, rate, "corrected"))
    sel = (small_map.rate_factor == 2) & (small_map.amplitude_frac == 1.0) & (small_map.frequency_hz == 225.0)
    assert small_map.steady_slips[sel][0] > 0
    # slow sines never reach the rate limit and stay in step
    slow = (small_map.rate_factor == 2) & (small_map.frequency_hz == 40.0)
    assert small_map.slips[slow].sum() == 0


def test_printed_inertia_loses_steps_at_the_tabulated_rate():
    """With Table 4's J_g = 1.5e-5 the corrected Eq. 23 bound (21.5 rad/s) lies below
    the tabulated 31.4 rad/s and full-stroke sines lose steps; the printed bound
    (132 rad/s) would call the valve safe."""
    p = PAPER_AS_PRINTED
    rate = p.theta_v / p.T
    assert sl.eq23_rate_bound(p, "corrected") < rate < sl.eq23_rate_bound(p, "printed")
    result = sl.step_loss_map(p, amplitudes=(0.25, 1.0), freqs_hz=(60.0, 100.0, 160.0), rate_factors=(1,),
                              progress=False)
    full = result.amplitude_frac == 1.0
    assert result.steady_slips[full].sum() > 0
    assert result.slips[~full].sum() == 0     # a quarter stroke stays below Eq. 22's 48 %


def test_summary_csv_and_plot(small_map, tmp_path):
    rows = sl.summary(small_map)
    assert [r["rate_factor"] for r in rows] == [1, 2]
    assert rows[0]["slipped_dwells"] == 0 and rows[1]["steady_slipped_dwells"] > 0
    text = sl.format_summary(small_map)
    assert "Eq. 23 rate bound: corrected (c = 0.630) 67.9 rad/s, printed (c = 3.88) 417.7 rad/s" in text
    path = sl.write_csv(small_map, tmp_path / "steploss.csv")
    data = np.genfromtxt(path, delimiter=",", names=True)
    assert len(data) == 2 * 3 * 4
    assert set(data.dtype.names) >= {"rate_factor", "rate_limit_rad_s", "amplitude_frac", "frequency_hz",
                                     "slips", "steady_slips", "eq22_corrected_critical_frac"}
    assert np.array_equal(data["slips"], small_map.slips)
    assert sl.plot_map(small_map, tmp_path / "map.png").stat().st_size > 10000


# ---------------------------------------------------------------------------
# CLI and bad input
# ---------------------------------------------------------------------------
def error_line(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("valve2d: error: ")
    return err[0]


def test_cli_steploss(tmp_path, capsys):
    out = tmp_path / "sl"
    assert main(["steploss", "--amplitudes", "0.5", "--freqs", "100:200:2", "--rate-factors", "1",
                 "--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "| 1 | 31.4 | 0/2 (0) |" in text
    assert (out / "steploss.csv").stat().st_size > 0 and (out / "steploss.png").stat().st_size > 0


@pytest.mark.parametrize("args, message", [
    (["--rate-factors", "0"], r"--rate-factors: 0 must be a positive number"),
    (["--rate-factors", "1,x"], r"--rate-factors: 'x' is not a number"),
    (["--rate-factors", ","], r"--rate-factors: empty list"),
    (["--rate-factors", "100"], r"rate factor 100: parameters: theta_v = 1.5708 rad is outside its physical range"),
    (["--amplitudes", "1.2"], r"--amplitudes: amplitude = 1.2 is 1.2 x the full stroke"),
    (["--amplitudes", "0.5,y"], r"--amplitudes: 'y' is not a number"),
    (["--freqs", "5:1000:3"], r"--freqs: F1 = 1000 Hz is at or beyond the controller's Nyquist limit"),
    (["--freqs", "0:100:3"], r"--freqs: F0 = 0.0 Hz must be positive"),
])
def test_cli_steploss_bad_input(args, message, tmp_path, capsys):
    assert main(["steploss", *args, "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    line = error_line(capsys)
    assert re.search(message, line), line


def test_cli_steploss_unwritable_output(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["steploss", "--amplitudes", "0.5", "--freqs", "100:200:2", "--out", str(blocker / "x")]) == 2
    assert "x: cannot create it (Not a directory)" in error_line(capsys)


@pytest.mark.parametrize("kwargs, message", [
    (dict(amplitudes=()), "empty step-loss map: no amplitudes given"),
    (dict(freqs_hz=()), "empty step-loss map: no frequencies given"),
    (dict(rate_factors=(-1,)), "rate factor -1 must be a positive number"),
    (dict(amplitudes=(0.0,)), r"amplitude = 0 must be a fraction"),
    (dict(freqs_hz=(2000.0,)), r"frequency = 2000 Hz is at or beyond"),
])
def test_step_loss_map_bad_input(kwargs, message):
    with pytest.raises(Valve2dError, match=message):
        sl.step_loss_map(progress=False, **kwargs)
