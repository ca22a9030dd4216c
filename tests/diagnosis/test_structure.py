"""structure.py: acceptance by structure on small synthetic residuals (noise of a known
spectrum, a known signature added), independent of any simulation."""
import math

import numpy as np
import pytest

from valve2d.sim.diagnosis.describe import RecordingInfo
from valve2d.sim.diagnosis.noise import MODEL_FORM_FLOOR, band_limit, white_spectrum
from valve2d.sim.diagnosis.structure import ResidualBlock, components, remaining

FS = 10000.0
SIGMA = 2e-4
BAND = band_limit(FS, 0.5e-3)
NOISE = white_spectrum(SIGMA, FS, "assumed white", dof=1e4)


def _dwell(f, amp=0.02, duration=0.2, rel=0j, third=0.0, seed=0, name=None):
    """A sine dwell's block: residual = noise + rel * (model's first harmonic) + third * amp * cos(3 w t)."""
    t = np.arange(int(duration * FS)) / FS
    info = RecordingInfo(name or f"d{f:g}", "digital", "sine", amp / 0.1257, f, (f,), (f, f), FS, float(t[-1]))
    c = amp * np.exp(1j * 0.3)
    model = np.real(c * np.exp(2j * np.pi * f * t))
    rng = np.random.default_rng(seed)
    residual = BAND.apply(rng.normal(0, SIGMA, len(t)))
    residual += np.real(rel * c * np.exp(2j * np.pi * f * t)) + third * amp * np.cos(6 * np.pi * f * t)
    return ResidualBlock(info.name, info.label, "x", info, t, residual, model, float(np.std(model)), NOISE, BAND)


def _gain_phase(gain, phase_rad):
    return (1 + gain) * np.exp(1j * phase_rad) - 1


def test_noise_alone_leaves_no_structure():
    false = sum(bool(remaining([_dwell(f, seed=100 * s + k) for k, f in enumerate((40.0, 120.0, 250.0))]))
                for s in range(30))
    assert false <= 1


def test_a_low_pass_gain_loss_is_named_for_what_it_is():
    """Gain loss growing with frequency and no phase: what a delay cannot produce."""
    blocks = [_dwell(f, rel=_gain_phase(g, 0.0), seed=k) for k, (f, g) in
              enumerate(((80.0, -0.03), (150.0, -0.06), (250.0, -0.11)))]
    [line] = [s for s in remaining(blocks) if s.kind == "line"]
    assert "gain loss" in line.signature and "grows with frequency" in line.signature
    assert "phase within noise" in line.signature
    assert "low-pass-like gain loss without the phase a delay would add" in line.signature
    gains = {d["frequency_hz"]: d["gain_error"] for d in line.details}
    assert gains[250.0] == pytest.approx(-0.11, abs=0.01)
    assert line.size_nrmse > 10 * line.noise_nrmse


def test_a_delay_is_named_delay_like():
    tau = 100e-6
    blocks = [_dwell(f, rel=_gain_phase(0.0, -2 * math.pi * f * tau), seed=k) for k, f in
              enumerate((60.0, 120.0, 250.0))]
    [line] = [s for s in remaining(blocks) if s.kind == "line"]
    assert "delay-like" in line.signature and "a delay of 100 us" in line.signature


def test_a_constant_gain_error_is_calibration_like():
    blocks = [_dwell(f, rel=-0.02, seed=k) for k, f in enumerate((40.0, 120.0, 250.0))]
    [line] = [s for s in remaining(blocks) if s.kind == "line"]
    assert "calibration-like" in line.signature


def test_model_form_error_below_the_floor_is_not_structure_however_significant():
    blocks = [_dwell(f, amp=0.2, rel=0.6 * MODEL_FORM_FLOOR, seed=k) for k, f in enumerate((40.0, 120.0))]
    comps = [c for b in blocks for c in components(b) if c.kind == "line"]
    assert all(c.z > 10 for c in comps)                  # seen, clearly
    assert remaining(blocks) == []                       # and not stated


def test_odd_harmonics_are_distortion_with_their_place_in_the_cycle():
    blocks = [_dwell(40.0, third=0.03, seed=1)]
    found = {s.kind: s for s in remaining(blocks)}
    assert "harmonics" in found and "odd" in found["harmonics"].signature
    assert "line" not in found


def test_a_static_error_on_the_plateaus_of_a_staircase():
    t = np.arange(int(0.1 * FS)) / FS
    edges = (0.025, 0.05, 0.075)
    rests = ((0.0, 0.0249), (0.025, 0.0499), (0.05, 0.0749), (0.075, 0.0999))
    info = RecordingInfo("s", "digital", "staircase", 0.2, None, (), (0.0, 100.0), FS, float(t[-1]),
                         motion=(0.025, 0.075), rests=rests, jumps=edges)
    model = 0.02 * np.searchsorted(edges, t, side="right")
    levels = np.array([0.0, 3e-4, -3e-4, 2e-4])[np.searchsorted(edges, t, side="right")]
    rng = np.random.default_rng(3)
    residual = BAND.apply(rng.normal(0, SIGMA, len(t)) + levels)
    block = ResidualBlock("s", info.label, "x", info, t, residual, model, float(np.std(model)), NOISE, BAND)
    kinds = {s.kind for s in remaining([block])}
    assert "levels" in kinds
    quiet = ResidualBlock("s", info.label, "x", info, t, BAND.apply(rng.normal(0, SIGMA, len(t))), model,
                          float(np.std(model)), NOISE, BAND)
    assert remaining([quiet]) == []
