"""Synthetic test campaigns: what a test rig would record on one valve.

A campaign is the recording set of `docs/recordings.md`: sine dwells at four
amplitudes (10, 25, 50, 100 % of the full stroke N_0*dtheta) and three
frequencies (20, 80, 200 Hz), one step and one chirp, 14 recordings on the
`digital` experiment. Each is a CSV (t, u, theta, x) sampled at 20 kHz plus a
sidecar that carries only what a rig engineer would write down: the experiment,
the NOMINAL parameters (the belief about the valve) and a neutral description.

The truth behind the recordings (the hidden effects of docs/physics.md section 6
and/or nominal parameters that are simply wrong on the "real" valve) is never
written into the recording directory: `generate_campaign` writes it to a file
the caller names, which must lie outside the set.

Measurement noise is Gaussian, independent per sample, with a standard
deviation of `noise_frac` of the signal's full scale:

    sigma_theta = noise_frac * N_0 * dtheta
    sigma_x     = noise_frac * R * tan(beta) * N_0 * dtheta

(full scales of the nominal valve: the sensors are ranged for the valve the rig
believes it tests). `RigNuisances` adds what a real rig adds on top of that
(docs/recordings.md section 2): an offset per recording and signal, mains hum
and its harmonics, coloured (low-passed and 1/f) noise, an ADC's quantization,
irregular sample times; any sample rate.

How concealed a truth is, is measured on the noise-free signals by the NRMSE of
`docs/recordings.md`: per signal, RMS(truth - nominal) / RMS(truth) over the whole set.
"""
from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .commands import Chirp, Sine, Step
from .effects import Effect, effects_from_list
from .errors import NumericalInstability, Valve2dError
from .model import default_timestep, physics_setup
from .parameters import PAPER, ValveParameters
from .recording import write_recording
from .simulate import Run, SimulationResult, simulate_batch

__all__ = ["SINE_AMPLITUDES_FRAC", "SINE_FREQUENCIES_HZ", "DEFAULT_SAMPLE_RATE_HZ", "DEFAULT_NOISE_FRAC",
           "DEMO_EFFECTS", "DEMO_SEED", "DEMO_NUISANCES", "DEMO_SAMPLE_RATE_HZ", "Multisine", "Staircase", "Ramp",
           "Windowed", "RigNuisances", "PlannedRecording", "campaign_plan", "full_scale", "true_parameters",
           "stable_timestep", "simulate_campaign", "resample", "set_nrmse", "difference_to_noise",
           "campaign_signals", "concealment", "scale_to_concealment", "generate_campaign", "rig_signals",
           "demo_campaign"]

SINE_AMPLITUDES_FRAC = (0.10, 0.25, 0.50, 1.00)   # of full stroke N_0*dtheta
SINE_FREQUENCIES_HZ = (20.0, 80.0, 200.0)
# dwell length per frequency: the stepper settles in ~5 ms (390 Hz, xi_m = 0.35),
# so after a 50 ms transient every dwell keeps >= 5 whole periods
DWELL_DURATION_S = {20.0: 0.30, 80.0: 0.15, 200.0: 0.10}
STEP_AMPLITUDE_FRAC = 0.50
# off the controller's sample grid (T = 0.5 ms) so that a linear replay of the
# sampled u gives the controller the very same u(t_k) as the original step
STEP_START_S = 0.01025
STEP_DURATION_S = 0.08
CHIRP_AMPLITUDE_FRAC = 0.25
CHIRP_BAND_HZ = (10.0, 300.0)
CHIRP_DURATION_S = 0.40
DEFAULT_SAMPLE_RATE_HZ = 20000.0
DEFAULT_NOISE_FRAC = 0.003
DEFAULT_DESCRIPTION = "test campaign on one valve"
SIGNALS = ("theta", "x")


@dataclass(frozen=True)
class Multisine:
    """Sum of sines sum_j a_j sin(2 pi f_j t + phi_j) [rad] (a rig's broadband test signal)."""

    amplitudes: tuple
    frequencies: tuple
    phases: tuple

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        out = np.zeros_like(t)
        for a, f, ph in zip(self.amplitudes, self.frequencies, self.phases):
            out = out + a * np.sin(2 * np.pi * f * t + ph)
        return out


@dataclass(frozen=True)
class Staircase:
    """Piecewise-constant levels [rad], each held for `hold` seconds from t = 0."""

    levels: tuple
    hold: float

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        k = np.clip(np.floor(t / self.hold).astype(int), 0, len(self.levels) - 1)
        return np.asarray(self.levels, dtype=float)[k]


@dataclass(frozen=True)
class Ramp:
    """Piecewise-linear command through the points (times [s], values [rad]), held beyond."""

    times: tuple
    values: tuple

    def __call__(self, t):
        return np.interp(np.asarray(t, dtype=float), self.times, self.values)


@dataclass(frozen=True)
class Windowed:
    """`command(t - start)` between `start` and `stop`, the rest value `rest` outside:
    a rig's record with the valve at rest before and after the motion."""

    command: object
    start: float
    stop: float
    rest: float = 0.0

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        inside = (t >= self.start) & (t < self.stop)
        return np.where(inside, self.command(np.clip(t - self.start, 0.0, None)), self.rest)


@dataclass(frozen=True)
class RigNuisances:
    """What a test rig adds to a signal that is not the valve (docs/recordings.md section 2).

    Sizes are fractions of the signal's full scale (`full_scale`); each recording
    draws its own offset (normal, sd `offset_frac`) and hum phases.

    - offset: a constant per recording and signal;
    - hum: mains lines at `mains_hz` * (1, 2, 3, ...) with amplitudes `hum_frac`;
    - noise: white (`white_frac`), plus first-order low-passed noise (`red_frac`
      RMS, corner `red_corner_hz`) and 1/f noise (`pink_frac` RMS, from 1 Hz to
      Nyquist): a coloured spectrum;
    - quantization: values rounded to `quantization_frac` of full scale;
    - sample times jittered by up to `jitter_frac` of the period (irregular sampling).
    """

    offset_frac: float = 0.0
    hum_frac: tuple = ()
    mains_hz: float = 50.0
    white_frac: float = 0.003
    red_frac: float = 0.0
    red_corner_hz: float = 100.0
    pink_frac: float = 0.0
    quantization_frac: float = 0.0
    jitter_frac: float = 0.0

    def sample_times(self, duration: float, sample_rate_hz: float, rng) -> np.ndarray:
        n = int(math.floor(duration * sample_rate_hz + 1e-9)) + 1
        t = np.arange(n) / sample_rate_hz
        if self.jitter_frac > 0:
            t[1:-1] += rng.uniform(-self.jitter_frac, self.jitter_frac, n - 2) / sample_rate_hz
        return t

    def noise(self, t: np.ndarray, scale: float, rng) -> np.ndarray:
        """Coloured noise on the sample times t (its spectrum set on a uniform grid)."""
        n = len(t)
        fs = (n - 1) / (t[-1] - t[0]) if n > 1 else 1.0
        out = rng.normal(0.0, self.white_frac * scale, n)
        if self.red_frac > 0:
            a = math.exp(-2 * math.pi * self.red_corner_hz / fs)
            w = rng.normal(0.0, 1.0, n)
            red = np.empty(n)
            acc = rng.normal(0.0, 1.0)
            for i, wi in enumerate(w.tolist()):
                acc = a * acc + math.sqrt(1 - a * a) * wi
                red[i] = acc
            out += self.red_frac * scale * red
        if self.pink_frac > 0:
            spec = np.fft.rfft(rng.normal(0.0, 1.0, n))
            f = np.fft.rfftfreq(n, 1.0 / fs)
            spec[1:] /= np.sqrt(np.maximum(f[1:], 1.0))
            spec[0] = 0.0
            pink = np.fft.irfft(spec, n)
            out += self.pink_frac * scale * pink / (np.std(pink) + 1e-300)
        return out

    def apply(self, t: np.ndarray, clean: np.ndarray, scale: float, rng) -> tuple[np.ndarray, dict]:
        """The recorded signal and the nuisances drawn for it (for the truth file)."""
        offset = float(rng.normal(0.0, self.offset_frac * scale)) if self.offset_frac > 0 else 0.0
        y = clean + offset + self.noise(t, scale, rng)
        hum = []
        for k, a in enumerate(self.hum_frac, start=1):
            if a > 0:
                phase = float(rng.uniform(0, 2 * np.pi))
                y = y + a * scale * np.sin(2 * np.pi * k * self.mains_hz * t + phase)
                hum.append({"frequency_hz": k * self.mains_hz, "amplitude": a * scale, "phase": phase})
        q = self.quantization_frac * scale
        if q > 0:
            y = q * np.round(y / q)
        return y, {"offset": offset, "hum": hum, "quantization_step": q}


@dataclass(frozen=True)
class PlannedRecording:
    """One experiment of the campaign: file stem, command, duration, description."""

    name: str
    command: object
    duration: float   # [s]
    description: str
    experiment: str = "digital"
    sample_rate_hz: float | None = None     # None: the campaign's rate


def campaign_plan(params: ValveParameters = PAPER) -> list[PlannedRecording]:
    """The 14 experiments of a campaign, amplitudes scaled to `params`' full stroke."""
    stroke = params.full_stroke
    plan = []
    for amp in SINE_AMPLITUDES_FRAC:
        for freq in SINE_FREQUENCIES_HZ:
            plan.append(PlannedRecording(
                f"sine_a{round(amp * 100):03d}_f{round(freq):03d}",
                Sine(amp * stroke, freq), DWELL_DURATION_S[freq],
                f"sine dwell, {amp * 100:g} % of full stroke, {freq:g} Hz"))
    plan.append(PlannedRecording(
        f"step_a{round(STEP_AMPLITUDE_FRAC * 100):03d}",
        Step(STEP_AMPLITUDE_FRAC * stroke, STEP_START_S), STEP_DURATION_S,
        f"step, {STEP_AMPLITUDE_FRAC * 100:g} % of full stroke at t = {STEP_START_S * 1e3:g} ms"))
    f0, f1 = CHIRP_BAND_HZ
    plan.append(PlannedRecording(
        f"chirp_a{round(CHIRP_AMPLITUDE_FRAC * 100):03d}",
        Chirp(CHIRP_AMPLITUDE_FRAC * stroke, f0, f1, CHIRP_DURATION_S), CHIRP_DURATION_S,
        f"linear chirp, {CHIRP_AMPLITUDE_FRAC * 100:g} % of full stroke, "
        f"{f0:g} to {f1:g} Hz in {CHIRP_DURATION_S:g} s"))
    return plan


def full_scale(params: ValveParameters = PAPER) -> dict[str, float]:
    """Sensor full scales: theta N_0*dtheta [rad], x R*tan(beta)*N_0*dtheta [m]."""
    return {"theta": params.full_stroke, "x": params.screw_lead * params.full_stroke}


def true_parameters(params: ValveParameters, recalibration: dict | None) -> ValveParameters:
    """The "real" valve's parameters: the nominal ones with `recalibration` applied."""
    if not recalibration:
        return params
    try:
        return params.replace(**recalibration)
    except Valve2dError as exc:
        raise Valve2dError(f"recalibration {recalibration}: {exc}") from None


def stable_timestep(params: ValveParameters, effects=(), sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ) -> float:
    """Integration step for a truth run: the simulator's own choice (model.default_timestep:
    the certified 50 us, or finer to resolve a compressible oil column) when the sampling
    grid holds it, else the largest 1/(k*sample_rate) below it, so that the recording's
    samples fall on the simulation's steps."""
    dt = default_timestep(physics_setup(params, tuple(effects), "digital"))
    ratio = 1.0 / (sample_rate_hz * dt)
    if abs(ratio - round(ratio)) <= 1e-9 * ratio and round(ratio) >= 1:
        return dt
    k = math.ceil(1.0 / (sample_rate_hz * dt) - 1e-9)
    return 1.0 / (k * sample_rate_hz)


def simulate_campaign(params: ValveParameters = PAPER, effects=(), recalibration: dict | None = None,
                      plan: list[PlannedRecording] | None = None, nthread: int | None = None,
                      ) -> list[SimulationResult]:
    """Simulate every experiment of the plan on the valve (params + recalibration,
    with the effects); the plan defaults to `campaign_plan(params)`."""
    effects = effects_from_list(effects)
    truth = true_parameters(params, recalibration)
    plan = campaign_plan(params) if plan is None else plan
    dt = stable_timestep(truth, effects)
    runs = [Run(rec.command, rec.duration, params=truth, effects=effects, dt=dt, label=rec.name)
            for rec in plan]
    return simulate_batch(runs, nthread=nthread)


def resample(result: SimulationResult, sample_rate_hz: float) -> dict[str, np.ndarray]:
    """Noise-free columns t, u, theta, x at `sample_rate_hz` (every k-th step when
    the step divides the sample period, else linear interpolation)."""
    n = int(math.floor(result.run.duration * sample_rate_hz + 1e-9)) + 1
    t = np.arange(n) / sample_rate_hz
    ratio = 1.0 / (sample_rate_hz * result.dt)
    k = round(ratio)
    if abs(ratio - k) < 1e-9 and (n - 1) * k < len(result.t):
        theta, x = result.theta[: (n - 1) * k + 1: k], result.x[: (n - 1) * k + 1: k]
    else:
        theta, x = np.interp(t, result.t, result.theta), np.interp(t, result.t, result.x)
    return {"t": t, "u": np.asarray(result.run.command(t), dtype=float), "theta": theta, "x": x}


def set_nrmse(recorded: list[dict], simulated: list[dict]) -> dict[str, float]:
    """NRMSE of docs/recordings.md per signal over a whole set:
    RMS(recorded - simulated) / RMS(recorded), all recordings concatenated."""
    out = {}
    for sig in SIGNALS:
        num = sum(float(np.sum((r[sig] - s[sig]) ** 2)) for r, s in zip(recorded, simulated))
        den = sum(float(np.sum(r[sig] ** 2)) for r in recorded)
        out[sig] = math.sqrt(num / den)
    return out


def difference_to_noise(truth: list[dict], nominal: list[dict], sigma: dict) -> dict[str, float]:
    """RMS over the set of (truth - nominal), noise-free, in units of the noise sigma
    (below ~1 the hidden truth is buried sample by sample)."""
    out = {}
    for sig in SIGNALS:
        num = sum(float(np.sum((a[sig] - b[sig]) ** 2)) for a, b in zip(truth, nominal))
        n = sum(a[sig].size for a in truth)
        out[sig] = math.sqrt(num / n) / sigma[sig] if sigma[sig] > 0 else math.inf
    return out


def campaign_signals(params: ValveParameters = PAPER, effects=(), recalibration: dict | None = None,
                     sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ) -> list[dict]:
    """Noise-free sampled columns of every recording of the campaign."""
    return [resample(r, sample_rate_hz) for r in simulate_campaign(params, effects, recalibration)]


def concealment(params: ValveParameters = PAPER, effects=(), recalibration: dict | None = None,
                sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ,
                nominal: list[dict] | None = None) -> dict[str, float]:
    """Noise-free NRMSE between the truth and the nominal model, per signal.

    `nominal` (the nominal campaign's `campaign_signals`) may be passed to avoid
    re-simulating it."""
    if nominal is None:
        nominal = campaign_signals(params, (), None, sample_rate_hz)
    truth = campaign_signals(params, effects, recalibration, sample_rate_hz)
    return set_nrmse(truth, nominal)


def scale_to_concealment(truth_at, target: float, m0: float, nominal: list[dict],
                         params: ValveParameters = PAPER, m_max: float = math.inf,
                         rel_tol: float = 0.1, accept: tuple[float, float] | None = None,
                         max_iter: int = 16):
    """Find the magnitude m of a hidden truth whose noise-free NRMSE change
    (the larger of theta and x) is `target`.

    Parameters
    ----------
    truth_at : callable m -> (effects, recalibration)
    target : float
        Wanted NRMSE change, e.g. 0.03.
    m0 : float
        First guess of the magnitude (> 0).
    nominal : list of dict
        `campaign_signals(params)` of the nominal valve.
    m_max : float
        Largest magnitude allowed (the parameter's physical range).
    rel_tol : float
        Stop when the NRMSE change is within this relative distance of target.
    accept : (lo, hi), optional
        If the target is not hit within `max_iter` tries, return the measured
        point closest to it whose NRMSE change lies in [lo, hi].

    Returns
    -------
    (m, nrmse) with nrmse the {theta, x} dict at m, or None when no magnitude
    below m_max reaches the target (e.g. the truth leaves the signals unchanged).

    The search fits NRMSE ~ c*m^a through the last two points (a secant in
    log-log, a clipped to [0.2, 5]) and, once the target is bracketed, keeps
    inside the bracket (bisecting in log m when the secant would leave it or
    crawl along one end): an effect whose visible regime starts at a threshold
    (a self-excited oscillation) is found too. A run that blows up numerically
    counts as too large.
    """
    def measure(m):
        effects, recal = truth_at(m)
        try:
            return set_nrmse(campaign_signals(params, effects, recal), nominal)
        except NumericalInstability:
            return None

    measured = []            # (m, nrmse dict)
    below, above = 0.0, math.inf   # bracket in m
    history = []             # (log m, log worst) of finite, positive points
    m, slope = min(m0, m_max), 1.0
    for _ in range(max_iter):
        value = measure(m)
        if value is None:
            above = min(above, m)
            m = math.sqrt(max(below, m * 1e-3) * m)
            continue
        worst = max(value.values())
        measured.append((m, value))
        if abs(worst / target - 1.0) <= rel_tol:
            return m, value
        if worst < target:
            below = max(below, m)
        else:
            above = min(above, m)
        if worst <= 0.0:
            if m >= m_max:
                break
            m = min(m * 10.0, m_max)
            continue
        history.append((math.log(m), math.log(worst)))
        if len(history) >= 2 and history[-1][0] != history[-2][0]:
            (x1, y1), (x2, y2) = history[-2], history[-1]
            slope = min(max((y2 - y1) / (x2 - x1), 0.2), 5.0)
        step = max(min((math.log(target) - history[-1][1]) / slope, 3.0), -3.0)
        new = min(math.exp(history[-1][0] + step), m_max)
        if below > 0.0 and math.isfinite(above):
            lo, hi = math.log(below), math.log(above)
            margin = 0.1 * (hi - lo)
            if not (lo + margin < math.log(new) < hi - margin):
                new = math.exp(0.5 * (lo + hi))
        if new == m and m >= m_max:
            break
        m = new
    if accept is not None:
        inside = [(abs(math.log(max(v.values()) / target)), mm, v) for mm, v in measured
                  if accept[0] <= max(v.values()) <= accept[1]]
        if inside:
            _, mm, v = min(inside, key=lambda item: item[0])
            return mm, v
    return None


def _check_outside(out_dir: Path, truth_path: Path) -> None:
    out = out_dir.resolve()
    tp = truth_path.resolve()
    if out == tp.parent or out in tp.parents:
        raise Valve2dError(f"{truth_path}: the truth file must lie outside the recording set {out_dir}")


def generate_campaign(out_dir, effects=(), recalibration: dict | None = None, *,
                      noise_frac: float = DEFAULT_NOISE_FRAC, seed: int = 0,
                      params: ValveParameters = PAPER,
                      sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ,
                      description: str = DEFAULT_DESCRIPTION,
                      truth_path=None, extra_truth: dict | None = None,
                      nuisances: RigNuisances | None = None,
                      plan: list[PlannedRecording] | None = None,
                      truth_dt: float | None = None) -> list[Path]:
    """Write one synthetic test campaign (14 recordings by default) on one valve.

    Parameters
    ----------
    out_dir : path
        The recording directory (created). Only the recordings go there.
    effects : sequence of Effect (or {"effect", "params"} dicts)
        Hidden effects present on the "real" valve.
    recalibration : dict, optional
        Nominal parameters that are wrong: their true values {name: value}.
    noise_frac : float
        Standard deviation of the white sensor noise, as a fraction of full scale
        (without `nuisances`).
    seed : int
        Seed of the noise generator (same seed, same files).
    params : ValveParameters
        The nominal valve (what the sidecars state).
    sample_rate_hz : float
        Sampling rate of the recordings (a planned recording may have its own).
    description : str
        Campaign description, written to every sidecar; must not hint at the truth.
    truth_path : path, optional
        Where to write the truth JSON; must lie outside `out_dir`.
    extra_truth : dict, optional
        More entries for the truth file (e.g. the benchmark's case category).
    nuisances : RigNuisances, optional
        What a rig adds (offsets, hum, coloured noise, quantization, jitter): a
        rig-like campaign. Every recording then starts with the valve at rest at its
        initial command, and the truth file lists the nuisances drawn.
    plan : list of PlannedRecording, optional
        The experiments (default `campaign_plan(params)`).
    truth_dt : float, optional
        Integration step of the truth (default: `stable_timestep`).

    Returns
    -------
    list of Path
        The CSV files written, in plan order.
    """
    out_dir = Path(out_dir)
    if truth_path is not None:
        _check_outside(out_dir, Path(truth_path))
    if not (math.isfinite(noise_frac) and noise_frac >= 0):
        raise Valve2dError(f"noise_frac = {noise_frac} must be a non-negative fraction of full scale")
    if not (math.isfinite(sample_rate_hz) and sample_rate_hz > 0):
        raise Valve2dError(f"sample_rate_hz = {sample_rate_hz} Hz must be positive")
    effects = effects_from_list(effects)
    recalibration = dict(recalibration or {})
    plan = campaign_plan(params) if plan is None else list(plan)
    scale = full_scale(params)
    rng = np.random.default_rng(seed)
    nominal_params = params.to_dict()
    paths = []
    drawn = {}
    if nuisances is None:
        results = simulate_campaign(params, effects, recalibration, plan)
        signals = [resample(r, rec.sample_rate_hz or sample_rate_hz) for r, rec in zip(results, plan)]
        sigma = {sig: noise_frac * scale[sig] for sig in SIGNALS}
        for rec, cols in zip(plan, signals):
            noisy = {"t": cols["t"], "u": cols["u"]}
            for sig in SIGNALS:
                noisy[sig] = cols[sig] + rng.normal(0.0, sigma[sig], cols[sig].shape)
            sidecar = {"experiment": "digital", "params": nominal_params,
                       "description": f"{description}: {rec.description}"}
            paths.append(write_recording(out_dir / f"{rec.name}.csv", noisy, sidecar))
    else:
        results, signals = rig_signals(params, effects, recalibration, plan, sample_rate_hz=sample_rate_hz, rng=rng,
                                       nuisances=nuisances, truth_dt=truth_dt)
        sigma = {sig: nuisances.white_frac * scale[sig] for sig in SIGNALS}
        for rec, cols in zip(plan, signals):
            noisy = {"t": cols["t"]} if rec.experiment == "valve" else {"t": cols["t"], "u": cols["u"]}
            drawn[rec.name] = {}
            for sig in SIGNALS:
                if rec.experiment == "valve" and sig == "theta":
                    noisy[sig] = cols[sig]          # the imposed rotation, measured without a nuisance here
                    continue
                noisy[sig], drawn[rec.name][sig] = nuisances.apply(cols["t"], cols[sig], scale[sig], rng)
            sidecar = {"experiment": rec.experiment, "params": nominal_params,
                       "description": f"{description}: {rec.description}"}
            paths.append(write_recording(out_dir / f"{rec.name}.csv", noisy, sidecar))
    if truth_path is not None:
        if nuisances is None:
            nominal = campaign_signals(params, (), None, sample_rate_hz)
        else:
            nominal = rig_signals(params, (), None, plan, sample_rate_hz=sample_rate_hz, rng=None,
                                  nuisances=nuisances, truth_dt=truth_dt, times=[c["t"] for c in signals])[1]
        truth = {
            "recording_set": str(out_dir),
            "effects": [e.to_dict() for e in effects],
            "recalibration": recalibration,
            "nominal_params": nominal_params,
            "noise_frac": noise_frac if nuisances is None else nuisances.white_frac,
            "noise_sigma": sigma,
            "seed": seed,
            "sample_rate_hz": sample_rate_hz,
            "concealment_nrmse": set_nrmse(signals, nominal),
            "difference_to_noise": difference_to_noise(signals, nominal, sigma),
            "slips": {rec.name: r.slip_count for rec, r in zip(plan, results) if r.slip_count},
        }
        if nuisances is not None:
            truth["nuisances"] = {"model": dataclasses.asdict(nuisances), "drawn": drawn}
        truth.update(extra_truth or {})
        truth_path = Path(truth_path)
        truth_path.parent.mkdir(parents=True, exist_ok=True)
        truth_path.write_text(json.dumps(truth, indent=2) + "\n")
    return paths


def rig_signals(params: ValveParameters, effects, recalibration, plan, *, sample_rate_hz: float, rng,
                nuisances: RigNuisances, truth_dt: float | None = None, times=None):
    """(results, noise-free columns) of a rig-like campaign: every run starts at rest at
    its initial command, is integrated at `truth_dt` and read at each recording's own
    (possibly jittered) sample times; `times` reuses given sample times."""
    from .diagnosis.replay import rest_started

    effects = effects_from_list(effects)
    truth = true_parameters(params, recalibration)
    dt = truth_dt if truth_dt is not None else stable_timestep(truth, effects)
    prepared = [rest_started(Run(rec.command, rec.duration + 2 * dt, params=truth, effects=effects,
                                 experiment=rec.experiment, dt=dt, label=rec.name)) for rec in plan]
    results = simulate_batch([run for run, _ in prepared])
    signals = []
    for k, (rec, (_run, lead), res) in enumerate(zip(plan, prepared, results)):
        fs = rec.sample_rate_hz or sample_rate_hz
        t = times[k] if times is not None else nuisances.sample_times(rec.duration, fs, rng)
        tt = res.t - lead
        signals.append({"t": t, "u": np.asarray(rec.command(t), dtype=float),
                        "theta": np.interp(t, tt, res.theta), "x": np.interp(t, tt, res.x)})
    return results, signals


# The README's demo: Coulomb friction on the spool rotation (docs/physics.md 6) of
# 10 mN m, 5.6 % of the holding torque T_m. Noise-free it changes theta by 2.7 %
# NRMSE over the set: 3.8 % at 10 % stroke and 20 Hz, 1.3 % at full stroke. The
# recordings are drawn like a rig's (docs/recordings.md section 2): 10 kHz, offsets
# of about 1 % of full scale, 50 Hz hum and its second harmonic, white plus
# low-passed noise, a 12-bit converter over +-full scale.
DEMO_EFFECTS = (Effect("rotary_friction", {"T_f": 0.010}),)
DEMO_SEED = 2024
DEMO_SAMPLE_RATE_HZ = 10000.0
DEMO_NUISANCES = RigNuisances(offset_frac=0.01, hum_frac=(0.003, 0.001), mains_hz=50.0, white_frac=0.002,
                              red_frac=0.002, red_corner_hz=100.0, quantization_frac=2.0 / 4096)


def demo_campaign(out_dir, truth_path=None) -> list[Path]:
    """The README demo: a rig-like campaign with one concealed effect (rotary friction).

    The truth goes to `truth_path`, by default `<out_dir>_truth.json` beside the
    recording directory."""
    out_dir = Path(out_dir)
    if truth_path is None:
        truth_path = out_dir.resolve().parent / f"{out_dir.resolve().name}_truth.json"
    return generate_campaign(out_dir, effects=DEMO_EFFECTS, seed=DEMO_SEED, sample_rate_hz=DEMO_SAMPLE_RATE_HZ,
                             nuisances=DEMO_NUISANCES, truth_path=truth_path, extra_truth={"case": "demo"})
