"""nuisance.py: hum found over the set, quantization from the spacing of values,
mostly-nuisance statements."""
import numpy as np
import pytest

from valve2d.sim.campaign import RigNuisances
from valve2d.sim.diagnosis.nuisance import HumSearch, find_mains, hum_lines, mostly_nuisance, quantization_step

FS = 10000.0


def _residual(n=1200, hum=(), mains=50.0, seed=0, red=0.003):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS
    y = RigNuisances(white_frac=0.002, red_frac=red, red_corner_hz=80.0).noise(t, 1.0, rng)
    for k, a in enumerate(hum, start=1):
        y = y + a * np.sin(2 * np.pi * k * mains * t + rng.uniform(0, 6))
    return t, y


@pytest.mark.parametrize("mains", [50.0, 60.0])
def test_hum_family_and_harmonics_found_over_a_set(mains):
    searches = [HumSearch(*_residual(hum=(0.006, 0.003), mains=mains, seed=s), (), 1000.0) for s in range(6)]
    base, harmonics = find_mains(searches)
    assert base == pytest.approx(mains, abs=0.5)
    assert 1 in harmonics and 2 in harmonics
    found, blocked = hum_lines(searches[0], base, harmonics)
    assert found[:2] == pytest.approx([mains, 2 * mains], abs=1.0) and blocked == []


def test_no_hum_in_coloured_noise_alone():
    false = 0
    for s in range(20):
        searches = [HumSearch(*_residual(seed=100 * s + k), (), 1000.0) for k in range(6)]
        base, harmonics = find_mains(searches)
        false += bool(harmonics)
    assert false <= 1


def test_a_hum_line_on_an_excited_line_is_not_separable():
    t, y = _residual(hum=(0.002,))
    s = HumSearch(t, y, excited=(50.0, 100.0), top_hz=1000.0)
    assert s.excluded(50.0) and not s.excluded(75.0)
    found, blocked = hum_lines(s, 50.0, {1: 40.0})
    assert found == [] and blocked == [50.0]


def test_quantization_step_from_the_spacing_of_values():
    rng = np.random.default_rng(5)
    y = 0.01 * np.sin(np.linspace(0, 20, 3000)) + rng.normal(0, 1e-4, 3000)
    q = 2.0 * 0.1257 / 4096
    assert quantization_step(q * np.round(y / q)) == pytest.approx(q, rel=1e-9)
    assert quantization_step(y) is None                         # continuous values
    assert quantization_step(np.round(y, 10)) is None            # a CSV's 10 digits are not an ADC


def test_mostly_nuisance_statements():
    t = np.arange(1000) / FS
    response = 0.01 * np.sin(2 * np.pi * 40 * t)
    assert mostly_nuisance(0.002, 0.0, response, "rad") is None
    assert "offset" in mostly_nuisance(0.02, 0.0, response, "rad")
    assert "hum" in mostly_nuisance(0.0, 0.02, response, "m")
    assert mostly_nuisance(0.0, 0.0, np.zeros(10)) == "no motion"
