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
believes it tests).

How concealed a truth is, is measured on the noise-free signals by the NRMSE of
`docs/recordings.md`: per signal, RMS(truth - nominal) / RMS(truth) over the whole set.
"""
from __future__ import annotations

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
class PlannedRecording:
    """One experiment of the campaign: file stem, command, duration, description."""

    name: str
    command: object
    duration: float   # [s]
    description: str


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


def generate_campaign(out_dir, effects=(), recalibration: dict | None = None,
                      noise_frac: float = DEFAULT_NOISE_FRAC, seed: int = 0,
                      params: ValveParameters = PAPER,
                      sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ,
                      description: str = DEFAULT_DESCRIPTION,
                      truth_path=None, extra_truth: dict | None = None) -> list[Path]:
    """Write one synthetic test campaign (14 recordings) on one valve.

    Parameters
    ----------
    out_dir : path
        The recording directory (created). Only the recordings go there.
    effects : sequence of Effect (or {"effect", "params"} dicts)
        Hidden effects present on the "real" valve.
    recalibration : dict, optional
        Nominal parameters that are wrong: their true values {name: value}.
    noise_frac : float
        Standard deviation of the sensor noise, as a fraction of full scale.
    seed : int
        Seed of the noise generator (same seed, same files).
    params : ValveParameters
        The nominal valve (what the sidecars state).
    sample_rate_hz : float
        Sampling rate of the recordings.
    description : str
        Campaign description, written to every sidecar; must not hint at the truth.
    truth_path : path, optional
        Where to write the truth JSON; must lie outside `out_dir`.
    extra_truth : dict, optional
        More entries for the truth file (e.g. the benchmark's case category).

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
    plan = campaign_plan(params)
    results = simulate_campaign(params, effects, recalibration, plan)
    signals = [resample(r, sample_rate_hz) for r in results]
    scale = full_scale(params)
    sigma = {sig: noise_frac * scale[sig] for sig in SIGNALS}
    rng = np.random.default_rng(seed)
    nominal_params = params.to_dict()
    paths = []
    for rec, cols in zip(plan, signals):
        noisy = {"t": cols["t"], "u": cols["u"]}
        for sig in SIGNALS:
            noisy[sig] = cols[sig] + rng.normal(0.0, sigma[sig], cols[sig].shape)
        sidecar = {"experiment": "digital", "params": nominal_params,
                   "description": f"{description}: {rec.description}"}
        paths.append(write_recording(out_dir / f"{rec.name}.csv", noisy, sidecar))
    if truth_path is not None:
        nominal = campaign_signals(params, (), None, sample_rate_hz)
        truth = {
            "recording_set": str(out_dir),
            "effects": [e.to_dict() for e in effects],
            "recalibration": recalibration,
            "nominal_params": nominal_params,
            "noise_frac": noise_frac,
            "noise_sigma": sigma,
            "seed": seed,
            "sample_rate_hz": sample_rate_hz,
            "concealment_nrmse": set_nrmse(signals, nominal),
            "difference_to_noise": difference_to_noise(signals, nominal, sigma),
            "slips": {rec.name: r.slip_count for rec, r in zip(plan, results) if r.slip_count},
        }
        truth.update(extra_truth or {})
        truth_path = Path(truth_path)
        truth_path.parent.mkdir(parents=True, exist_ok=True)
        truth_path.write_text(json.dumps(truth, indent=2) + "\n")
    return paths


# The README's demo: Coulomb friction on the spool rotation (docs/physics.md 6) of
# 10 mN m, 5.6 % of the holding torque T_m. Noise-free it changes theta by 2.7 %
# NRMSE over the set: 3.8 % at 10 % stroke and 20 Hz, 1.3 % at full stroke.
DEMO_EFFECTS = (Effect("rotary_friction", {"T_f": 0.010}),)
DEMO_SEED = 2024


def demo_campaign(out_dir, truth_path=None) -> list[Path]:
    """The README demo: a campaign with one concealed effect (rotary friction).

    The truth goes to `truth_path`, by default `<out_dir>_truth.json` beside the
    recording directory."""
    out_dir = Path(out_dir)
    if truth_path is None:
        truth_path = out_dir.resolve().parent / f"{out_dir.resolve().name}_truth.json"
    return generate_campaign(out_dir, effects=DEMO_EFFECTS, seed=DEMO_SEED,
                             truth_path=truth_path, extra_truth={"case": "demo"})
