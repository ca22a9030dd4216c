"""What a test rig records and adds, for the rig-like blind benchmark (generate_rig.py).

* Recording sets: 1, 6 or 14-20 recordings of different kinds, lengths and sample
  rates; digital-valve commands (sine dwells, steps, chirps, multisines, staircases,
  ramps, band-limited random u, rest before and after, starts at rest off the null)
  and, in some sets, valve-rig recordings with an imposed spool angle.
* Sample times: 5, 10, 25, 50 kHz and rates that are not a multiple of the 25 us
  replay step (8, 12.8, 16.384, 20.48, 44.1 kHz); in some sets timestamped jitter
  (the t column holds the real, irregular sample instants).
* Measurement nuisances (docs/recordings.md section 2): constant offsets, an ADC's
  quantisation, mains hum at 50 or 60 Hz (off nominal by up to +-0.1 %) with
  harmonics, coloured noise (pink, low-passed white, AR(1), white plus pink).
* Model-form error (the rig is never the model): an anti-alias filter on both sensors,
  PWM edge latency and duty quantisation, a little unmodelled damping.

Every draw is from a numpy Generator passed in, so a case seed reproduces its set.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import signal as sps
from signals import Signal, chirp, constant, piecewise_linear, ramp, sine, step

RATES_HZ = (5000.0, 10000.0, 25000.0, 50000.0, 8000.0, 12800.0, 16384.0, 20480.0, 44100.0)
DIGITAL_SHAPES = ("sine", "step", "chirp", "multisine", "staircase", "ramp", "random")
VALVE_SHAPES = ("sine", "multisine", "square")
PREROLL_S = 0.02     # the valve sits at its rest command this long before every recording


@dataclass
class Recording:
    """One planned recording: what the rig did and how it sampled."""

    name: str
    experiment: str            # "digital" or "valve"
    shape: str
    signal: Signal             # u(t) (digital) or the imposed theta(t) (valve)
    duration: float            # [s]
    rate_hz: float
    jitter_frac: float         # timestamped jitter: sigma of the sample instants / period
    times: np.ndarray = field(default=None, repr=False)
    summary: str = ""          # for the truth file only (never in the recording set)

    @property
    def rest(self) -> float:
        """The command (or imposed angle) the valve rests at before t = 0."""
        return self.signal.at_zero()


def _u(rng, lo, hi):
    return float(rng.uniform(lo, hi))


def _logu(rng, lo, hi):
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _offset(rng, stroke, room, p=0.35):
    """A rest angle off the null (with probability p), leaving `room` of the stroke free."""
    if rng.random() >= p:
        return 0.0
    return _u(rng, -1, 1) * max(0.0, 0.95 * stroke - room)


def draw_digital(rng, stroke: float, shape: str, scale: float = 1.0):
    """(Signal, duration, summary) of one digital-valve command; `scale` stretches its
    length (a single-recording set is longer, a large set's recordings shorter)."""
    if shape == "sine":
        f = _logu(rng, 5.0, 300.0)
        amp = _u(rng, 0.05, 0.9) * stroke
        base = _offset(rng, stroke, amp)
        lead_in = _u(rng, 0.0, 0.03)
        body = min(max(0.05 + 6.0 / f, 0.1), 0.4) * scale
        tail = _u(rng, 0.0, 0.03)
        sig = (constant(base) if base else Signal()) + sine(amp, f, 0.0, lead_in, lead_in + body)
        return sig, lead_in + body + tail, f"sine {amp / stroke:.0%} of stroke at {f:.1f} Hz, rest {base / stroke:+.0%}"
    if shape == "step":
        base = _offset(rng, stroke, 0.5 * stroke, p=0.5)
        t1 = _u(rng, 0.005, 0.03)
        room_up, room_down = 0.95 * stroke - base, 0.95 * stroke + base
        amp = _u(rng, 0.1, 0.7) * stroke * (1 if rng.random() < 0.5 else -1)
        amp = min(amp, room_up) if amp > 0 else max(amp, -room_down)
        sig = (constant(base) if base else Signal()) + step(amp, t1)
        end = t1 + _u(rng, 0.03, 0.08) * scale
        if rng.random() < 0.6:
            sig = sig + step(-amp, end)
            end += _u(rng, 0.03, 0.06)
        return sig, end, f"step {amp / stroke:+.0%} of stroke from rest {base / stroke:+.0%}"
    if shape == "chirp":
        amp = _u(rng, 0.05, 0.35) * stroke
        f0, f1 = _u(rng, 5.0, 20.0), _u(rng, 150.0, 350.0)
        t0, sweep = _u(rng, 0.0, 0.02), _u(rng, 0.25, 0.45) * scale
        return chirp(amp, f0, f1, t0, t0 + sweep), t0 + sweep + _u(rng, 0.0, 0.02), \
            f"chirp {amp / stroke:.0%} of stroke {f0:.0f}-{f1:.0f} Hz"
    if shape == "multisine":
        n = int(rng.integers(3, 7))
        freqs = np.sort([_logu(rng, 8.0, 300.0) for _ in range(n)])
        phases = rng.uniform(0, 2 * math.pi, n)
        t0, body = _u(rng, 0.005, 0.03), _u(rng, 0.15, 0.3) * scale
        grid = np.linspace(0, body, 4000)
        raw = sum(np.sin(2 * math.pi * f * grid + ph) for f, ph in zip(freqs, phases))
        peak = _u(rng, 0.1, 0.6) * stroke
        amp = peak / np.max(np.abs(raw))
        sig = Signal()
        for f, ph in zip(freqs, phases):
            sig = sig + sine(amp, f, ph, t0, t0 + body)
        return sig, t0 + body + _u(rng, 0.005, 0.03), \
            f"multisine {n} lines {freqs[0]:.0f}-{freqs[-1]:.0f} Hz, peak {peak / stroke:.0%}"
    if shape == "staircase":
        n = int(rng.integers(4, 9))
        levels = rng.uniform(-0.6, 0.6, n) * stroke
        base = _offset(rng, stroke, 0.6 * stroke, p=0.5)
        sig, t, prev = (constant(base) if base else Signal()), _u(rng, 0.005, 0.02), base
        for lv in levels:
            sig = sig + step(lv - prev, t)
            prev, t = lv, t + _u(rng, 0.015, 0.045) * scale
        return sig, t, f"staircase of {n} levels from rest {base / stroke:+.0%}"
    if shape == "ramp":
        amp = _u(rng, 0.2, 0.8) * stroke * (1 if rng.random() < 0.5 else -1)
        t0, up, hold, down = _u(rng, 0.0, 0.02), _u(rng, 0.005, 0.06), _u(rng, 0.01, 0.04) * scale, _u(rng, 0.005, 0.06)
        sig = ramp(amp, t0, t0 + up) + ramp(-amp, t0 + up + hold, t0 + up + hold + down)
        end = t0 + up + hold + down + _u(rng, 0.01, 0.03)
        return sig, end, f"trapezoid {amp / stroke:+.0%} of stroke, ramps {up * 1e3:.0f}/{down * 1e3:.0f} ms"
    if shape == "random":
        body = _u(rng, 0.15, 0.35) * scale
        fc = _logu(rng, 20.0, 150.0)
        knots = np.arange(0.0, body + 1e-12, 0.25e-3)
        sos = sps.butter(4, fc, fs=1.0 / 0.25e-3, output="sos")
        raw = sps.sosfiltfilt(sos, rng.normal(size=len(knots)))
        window = np.minimum(1.0, np.minimum(knots, body - knots) / 0.01).clip(0.0)   # rest before and after
        raw = raw * window
        peak = _u(rng, 0.1, 0.5) * stroke
        values = raw * peak / np.max(np.abs(raw))
        t0 = _u(rng, 0.005, 0.02)
        return piecewise_linear(t0 + knots, values), t0 + body + _u(rng, 0.005, 0.02), \
            f"band-limited random u to {fc:.0f} Hz, peak {peak / stroke:.0%}"
    raise ValueError(shape)


def draw_valve(rng, stroke: float, shape: str, scale: float = 1.0):
    """(Signal, duration, summary) of an imposed spool angle (the paper's Fig. 4 rig)."""
    if shape == "sine":
        f, amp = _logu(rng, 10.0, 300.0), _u(rng, 0.05, 0.4) * stroke
        t0 = _u(rng, 0.005, 0.02)
        body = min(max(0.04 + 6.0 / f, 0.06), 0.25) * scale
        return sine(amp, f, 0.0, t0, t0 + body), t0 + body + _u(rng, 0.005, 0.02), \
            f"imposed sine {amp / stroke:.0%} of stroke at {f:.1f} Hz"
    if shape == "multisine":
        n = int(rng.integers(3, 6))
        freqs = np.sort([_logu(rng, 10.0, 300.0) for _ in range(n)])
        phases = rng.uniform(0, 2 * math.pi, n)
        t0, body = _u(rng, 0.005, 0.02), _u(rng, 0.1, 0.2) * scale
        grid = np.linspace(0, body, 3000)
        raw = sum(np.sin(2 * math.pi * f * grid + ph) for f, ph in zip(freqs, phases))
        amp = _u(rng, 0.05, 0.35) * stroke / np.max(np.abs(raw))
        sig = Signal()
        for f, ph in zip(freqs, phases):
            sig = sig + sine(amp, f, ph, t0, t0 + body)
        return sig, t0 + body + _u(rng, 0.005, 0.02), f"imposed multisine {n} lines {freqs[0]:.0f}-{freqs[-1]:.0f} Hz"
    if shape == "square":   # a mechanical actuator: fast ramps, not jumps
        amp, half, rise = _u(rng, 0.05, 0.4) * stroke, _u(rng, 0.002, 0.015), _u(rng, 1e-4, 4e-4)
        t, sig, level = _u(rng, 0.005, 0.015), Signal(), 0.0
        for k in range(int(rng.integers(3, 8))):
            new = amp if k % 2 == 0 else -amp
            sig = sig + ramp(new - level, t, t + rise)
            level, t = new, t + half
        sig = sig + ramp(-level, t, t + rise)
        return sig, t + _u(rng, 0.01, 0.02), (
            f"imposed square wave {amp / stroke:.0%} of stroke, {half * 1e3:.1f} ms half period, "
            f"{rise * 1e6:.0f} us ramps")
    raise ValueError(shape)


def sample_times(rng, duration: float, rate: float, jitter_frac: float) -> np.ndarray:
    """t_i = i/rate on [0, duration], or the real instants of a jittery clock (timestamped)."""
    n = int(math.floor(duration * rate + 1e-9)) + 1
    t = np.arange(n) / rate
    if jitter_frac > 0.0:
        t = t + rng.normal(0.0, jitter_frac / rate, n).clip(-0.45 / rate, 0.45 / rate)
        t[0] = 0.0
        t = np.clip(t, 0.0, duration)
        t = np.maximum.accumulate(t)
        t[1:] = np.maximum(t[1:], t[:-1] + 1e-3 / rate)   # strictly increasing
        t = t[t <= duration]
    return t


def draw_recording_set(rng, stroke: float, size: int, with_valve: bool, force_valve_square: bool = False):
    """The recordings of one set: a mix of shapes, lengths and rates, names that say nothing."""
    recs = []
    n_valve = 0
    if with_valve and size > 1:
        n_valve = int(rng.integers(1, min(3, size - 1) + 1))
    if force_valve_square:
        n_valve = max(n_valve, 2 if size > 2 else 1)
    shapes = [DIGITAL_SHAPES[i % len(DIGITAL_SHAPES)] for i in rng.permutation(max(size - n_valve, 0))]
    if size == 1 and not force_valve_square:
        shapes = [str(rng.choice(["chirp", "multisine", "random", "staircase"]))]
    jitter = _u(rng, 0.02, 0.15) if rng.random() < 0.25 else 0.0
    scale = 2.0 if size == 1 else (0.6 if size >= 10 else 1.0)   # a large set: 2-3 s in all
    for shape in shapes:
        sig, dur, summary = draw_digital(rng, stroke, shape, scale)
        recs.append(Recording("", "digital", shape, sig, dur, float(rng.choice(RATES_HZ)), jitter, summary=summary))
    for k in range(n_valve):
        shape = "square" if force_valve_square and k == 0 else str(rng.choice(VALVE_SHAPES))
        sig, dur, summary = draw_valve(rng, stroke, shape, scale)
        recs.append(Recording("", "valve", shape, sig, dur, float(rng.choice(RATES_HZ)), jitter, summary=summary))
    order = rng.permutation(len(recs))
    recs = [recs[i] for i in order]
    for i, rec in enumerate(recs, start=1):
        rec.name = f"run_{i:02d}"
        rec.times = sample_times(rng, rec.duration, rec.rate_hz, rec.jitter_frac)
    return recs


# ------------------------------------------------------------------ nuisances ----
NOISE_KINDS = ("pink", "lowpass", "ar1", "white+pink")


def coloured_noise(rng, n: int, kind: str, sigma: float, rate: float, params: dict) -> np.ndarray:
    """Stationary noise of a given per-sample sigma and spectrum (never white alone)."""
    white = rng.normal(size=n)
    if kind == "pink" or kind == "white+pink":
        spec = np.fft.rfft(rng.normal(size=n))
        f = np.fft.rfftfreq(n, 1.0 / rate)
        f[0] = f[1] if n > 1 else 1.0
        pink = np.fft.irfft(spec / np.sqrt(np.maximum(f, params.get("f_low", 1.0))), n)
        pink = pink / (np.std(pink) or 1.0)
        y = pink if kind == "pink" else (white + pink) / math.sqrt(2.0)
    elif kind == "lowpass":
        a = math.exp(-2 * math.pi * params["f_c"] / rate)
        y = sps.lfilter([1 - a], [1, -a], white)
    elif kind == "ar1":
        y = sps.lfilter([1.0], [1, -params["rho"]], white)
    else:
        raise ValueError(kind)
    return sigma * y / (np.std(y) or 1.0)


def draw_set_nuisances(rng, full_scale: dict) -> dict:
    """The rig's sensors and mains: one draw per recording set."""
    mains = float(rng.choice([50.0, 60.0])) * (1.0 + _u(rng, -1e-3, 1e-3))
    harmonics = [1, 2, 3] if rng.random() < 0.5 else [1, 3, 5]
    bits = int(rng.choice([12, 14, 16]))
    out = {"mains_hz": mains, "harmonics": harmonics, "adc_bits": bits, "signals": {}}
    for sig, fs in full_scale.items():
        kind = str(rng.choice(NOISE_KINDS))
        params = {"lowpass": {"f_c": _u(rng, 0.03, 0.25)}, "ar1": {"rho": _u(rng, 0.6, 0.95)},
                  "pink": {"f_low": _u(rng, 1.0, 20.0)}, "white+pink": {"f_low": _u(rng, 1.0, 20.0)}}[kind]
        a1 = _u(rng, 0.0003, 0.003) * fs
        out["signals"][sig] = {
            "full_scale": fs,
            "offset": _u(rng, -1.5, 1.5) * 0.01 * fs * (2.0 if sig == "x" else 1.0),
            "noise": {"kind": kind, "sigma": _u(rng, 0.002, 0.0035) * fs, **params},
            "hum_amplitudes": [a1] + [a1 * _u(rng, 0.1, 0.6) for _ in harmonics[1:]],
            "quantization_step": 2.5 * fs / 2**bits,
        }
    return out


def apply_nuisances(rng, t: np.ndarray, clean: dict, rate: float, set_nuisances: dict) -> tuple[dict, dict]:
    """Offsets, hum, coloured noise and quantisation on the noise-free measured signals;
    returns (recorded, what was added for the truth file)."""
    recorded, added = {}, {}
    for sig, y in clean.items():
        spec = set_nuisances["signals"][sig]
        offset = spec["offset"] + _u(rng, -1e-3, 1e-3) * spec["full_scale"]   # the set's offset, drifting a little
        phases = rng.uniform(0, 2 * math.pi, len(set_nuisances["harmonics"]))
        hum = np.zeros_like(t)
        lines = []
        for k, amp, ph in zip(set_nuisances["harmonics"], spec["hum_amplitudes"], phases):
            f = k * set_nuisances["mains_hz"]
            hum += amp * np.sin(2 * math.pi * f * t + ph)
            lines.append({"frequency_hz": f, "amplitude": amp, "phase": float(ph)})
        noise_spec = spec["noise"]
        noise = coloured_noise(rng, len(t), noise_spec["kind"], noise_spec["sigma"], rate,
                               {k: v for k, v in noise_spec.items() if k not in ("kind", "sigma")})
        q = spec["quantization_step"]
        recorded[sig] = np.round((y + offset + hum + noise) / q) * q
        added[sig] = {"offset": offset, "hum": lines, "noise": noise_spec, "quantization_step": q,
                      "noise_rms": float(np.std(noise))}
    return recorded, added


# ---------------------------------------------------------------- model form ----
def draw_model_form(rng) -> dict:
    """Small ways the rig is not the model (documented in README; each below what the
    diagnosis should call physics: their measured size is in every truth file)."""
    return {
        "f_aa": _u(rng, 60e3, 120e3),                # analogue anti-alias filter of both sensors [Hz]
        "pwm_delay": _u(rng, 0.2e-6, 1.0e-6),        # driver latency of the field schedule [s]
        "pwm_quantum": 1.0 / float(rng.choice([1024, 2048, 4096])),   # PWM timer resolution (of T)
        "B_s": _u(rng, 0.002, 0.006) * 2.57e-3,      # unmodelled spool rotary damping [N m s/rad] (0.2-0.6 % of B_r)
        "b_x": _u(rng, 0.2, 1.0),                    # unmodelled axial damping [N s/m] (bridge: 1.9e4)
    }
