"""Options and checks shared by the subcommands (the CLI's only argument parsing).

- `add_valve_arguments` / `valve_from_args`: the valve (parameter set, file,
  overrides, effects, timestep, controller mode), the same for every command
  that simulates;
- `add_progress_argument`, `progress_enabled`: `--no-progress`;
- number lists (`parse_number_list`, `parse_amplitudes`, `parse_frequencies`);
- checks made before any work: output paths (`sim/io.py`), and the memory a
  batch of runs would need (`check_budget`).
"""
from __future__ import annotations

import contextlib
import math
import os
import warnings

from ..errors import Valve2dError
from ..io import check_output_file, prepare_output_dir

__all__ = ["add_valve_arguments", "add_sweep_arguments", "valve_from_args", "add_progress_argument", "progress_enabled",
           "parse_number_list", "parse_amplitudes", "parse_frequencies", "check_output_file",
           "prepare_output_dir", "prepare_outputs", "check_budget", "estimate_cost", "quiet_library_warnings",
           "MODES"]

MODES = ("pwm", "smooth")
#: cost of one integration step on one core, for the estimate quoted when a run is refused
#: (benchmarks/README.md: 1.87 us a step on the 2-core reference machine)
STEP_COST_S = 2e-6
#: doubles kept per step besides MuJoCo's state: controls and the result's arrays
_DOUBLES_PER_STEP = 24
#: a batch may use at most this share of the memory available now
_MEMORY_SHARE = 0.8


# ---------------------------------------------------------------------------
# the valve
# ---------------------------------------------------------------------------
def add_valve_arguments(p, numerics: bool = True) -> None:
    """Options shared by every command that builds a valve: parameters and effects, and
    (`numerics`) the timestep and the controller mode."""
    from ..parameters import PARAMETER_SETS

    g = p.add_argument_group("the valve (names and SI units of docs/physics.md sections 5 and 6)")
    g.add_argument("--param-set", default="paper", choices=list(PARAMETER_SETS),
                   help="named parameter set (docs/physics.md section 5); `valve2d params` lists them")
    g.add_argument("--params", metavar="FILE", help="TOML or JSON file of parameter names and values "
                                                     "(SI units, angles in rad) overriding the set")
    g.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override one parameter, e.g. --set h0=0.06e-3 (SI, angles in rad); repeatable")
    g.add_argument("--effect", action="append", default=[], metavar="NAME[:PARAM=VALUE,...]",
                   help="switch on an effect, e.g. --effect rotary_friction:T_f=2e-3; repeatable; "
                        "`valve2d effects` lists every effect with its parameters, units and ranges")
    if not numerics:
        return
    g.add_argument("--dt", type=float, default=None, metavar="SECONDS",
                   help="integration timestep [s] (default 25e-6, smaller with oil_compressibility); at most "
                        "T/2 and below the stability limit; bode needs a divisor of T")
    g.add_argument("--mode", default="pwm", choices=list(MODES),
                   help="controller field: pwm (duty cycle between adjacent steps, as the rig) or "
                        "smooth (the microstep angle directly)")


def _effect(text: str, params):
    """--effect text -> Effect; a parameter of an effect acting on the model that is also a
    nominal parameter (oil_compressibility's bulk_modulus) defaults to the parameter set's value."""
    from ..effects import VOCABULARY, parse_effect

    name, colon, rest = text.partition(":")
    spec = VOCABULARY.get(name.strip())
    if spec is not None and spec.acts_on == "model":
        given = {item.split("=", 1)[0].strip() for item in rest.split(",") if "=" in item}
        fill = [k for k, (default, *_) in spec.params.items()
                if default is None and k not in given and hasattr(params, k)]
        if fill:
            extra = ",".join(f"{k}={getattr(params, k)!r}" for k in fill)
            text = f"{text}{',' if rest.strip() else ('' if colon else ':')}{extra}"
    return parse_effect(text)


def valve_from_args(args):
    """(ValveParameters, tuple of Effect) from the options of `add_valve_arguments`."""
    from ..parameters import load_parameter_file, parameter_set, parse_assignment

    params = parameter_set(args.param_set)
    if args.params:
        params = load_parameter_file(args.params, base=params)
    overrides = dict(parse_assignment(s) for s in args.set)
    if overrides:
        params = params.replace(**overrides)
    effects = tuple(_effect(e, params) for e in args.effect)
    names = [e.name for e in effects]
    if len(set(names)) != len(names):
        twice = sorted({n for n in names if names.count(n) > 1})[0]
        raise Valve2dError(f"--effect {twice} was given twice")
    dt = getattr(args, "dt", None)
    if dt is not None and not (math.isfinite(dt) and dt > 0):
        raise Valve2dError(f"--dt = {dt:g} s must be a positive number")
    return params, effects


# ---------------------------------------------------------------------------
# progress
# ---------------------------------------------------------------------------
def add_sweep_arguments(p, amplitudes, f_min_hz: float, points: int, nyquist_fraction: float) -> None:
    """--amplitudes and --freqs of a sine-dwell sweep (bode, steploss), with their defaults."""
    p.add_argument("--amplitudes", default=",".join(f"{a:g}" for a in amplitudes), metavar="A,B,...",
                   help="comma-separated amplitudes, fractions of the full stroke in (0, 1]")
    p.add_argument("--freqs", default=None, metavar="F0:F1:N",
                   help=f"N log-spaced frequencies from F0 to F1 [Hz] (default {f_min_hz:g} Hz to {nyquist_fraction:g} "
                        f"of the Nyquist frequency 1/(2T), {points} points)")


def add_progress_argument(p) -> None:
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def progress_enabled(args) -> bool:
    return not getattr(args, "no_progress", False)


# ---------------------------------------------------------------------------
# numbers
# ---------------------------------------------------------------------------
def parse_number_list(text: str, option: str, empty: str) -> list[float]:
    """'a,b,c' -> [a, b, c] for a CLI option; `empty` says what an empty list means."""
    items = [s.strip() for s in str(text).split(",") if s.strip()]
    if not items:
        raise Valve2dError(f"{option}: {empty}")
    out = []
    for s in items:
        try:
            out.append(float(s))
        except ValueError:
            raise Valve2dError(f"{option}: '{s}' is not a number") from None
    return out


def parse_amplitudes(text: str, stroke: float | None = None, empty: str = "empty sweep, give e.g. 0.1,0.25,0.5,1"):
    """Comma-separated fractions of the full stroke, each in (0, 1]."""
    from ..commands import check_amplitude

    return [check_amplitude(value, "--amplitudes: amplitude", stroke)
            for value in parse_number_list(text, "--amplitudes", empty)]


def parse_frequencies(text: str, params):
    """'F0:F1:N' -> N log-spaced frequencies from F0 to F1 [Hz], each below Nyquist 1/(2T)."""
    import numpy as np

    from ..commands import check_frequency

    fields_ = str(text).split(":")
    if len(fields_) != 3:
        raise Valve2dError(f"--freqs expects F0:F1:N (Hz, Hz, number of points), got '{text}'")
    try:
        f0, f1 = float(fields_[0]), float(fields_[1])
    except ValueError:
        raise Valve2dError(f"--freqs: '{text}': F0 and F1 must be numbers [Hz]") from None
    try:
        n = int(fields_[2])
    except ValueError:
        raise Valve2dError(f"--freqs: '{text}': N must be a whole number of points") from None
    if n < 1:
        raise Valve2dError(f"--freqs: empty sweep (N = {n} points)")
    nyquist = 0.5 / params.T
    check_frequency(f0, nyquist, "--freqs: F0")
    check_frequency(f1, nyquist, "--freqs: F1")
    return np.geomspace(f0, f1, n)


# ---------------------------------------------------------------------------
# memory and time, before any work
# ---------------------------------------------------------------------------
def _available_memory_bytes() -> float:
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return math.inf


def _bytes(n: float) -> str:
    for unit, size in (("PB", 1e15), ("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


def _seconds(s: float) -> str:
    for unit, size in (("years", 3.15e7), ("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if s >= size:
            return f"{s / size:.3g} {unit}"
    return f"{s:.3g} s"


def estimate_cost(runs) -> tuple[float, float, float, float]:
    """(integration steps, bytes of memory, seconds on one core, timestep of the first
    run) that `simulate_batch(runs)` would need, from each run's duration, timestep
    and MuJoCo state size."""
    import mujoco

    from ..model import build_model

    steps = memory = 0.0
    first_dt = math.nan
    for run in runs:
        if not (math.isfinite(run.duration) and run.duration > 0):
            raise Valve2dError(f"--duration = {run.duration:g} s must be positive")
        m, _ = build_model(run.params, run.effects, run.experiment, run.dt)
        if math.isnan(first_dt):
            first_dt = m.opt.timestep
        n = run.duration / m.opt.timestep
        per_step = 8.0 * (mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS) + m.nu
                          + m.nuserdata + _DOUBLES_PER_STEP)
        steps += n
        memory += n * per_step
    return steps, memory, steps * STEP_COST_S, first_dt


def check_budget(runs, what: str = "this run") -> None:
    """Refuse, before any work, runs whose trajectories would not fit in memory,
    with the estimate of memory and time."""
    steps, memory, seconds, dt = estimate_cost(runs)
    available = _available_memory_bytes()
    if memory > _MEMORY_SHARE * available:
        raise Valve2dError(
            f"{what} needs {steps:.3g} integration steps at dt = {dt:g} s: about {_bytes(memory)} of memory for the "
            f"trajectories (available: {_bytes(available)}) and {_seconds(seconds)} of computing on one core; "
            f"shorten it")


# ---------------------------------------------------------------------------
# warnings
# ---------------------------------------------------------------------------
@contextlib.contextmanager
def quiet_library_warnings():
    """Warnings raised inside the libraries valve2d drives (matplotlib's layout and
    font notices, numpy's floating-point notices inside a fit, python-control's
    deprecations) are not the user's business: valve2d reports what matters
    itself, as `valve2d: warning: ...` lines. Tests still see every warning."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def prepare_outputs(folder, names, what: str = "output folder"):
    """An output folder (created if missing) and the files the command will write in
    it, all checked before any work; returns the folder."""
    out = prepare_output_dir(folder, what)
    for name in names:
        check_output_file(out / name, "output")
    return out
