"""The study file (TOML): what to vary, what to characterise, where to write.

    [study]            name, seed, valves (number of draws), sampling, base, params_file
    [fixed]            parameters of docs/physics.md section 5 held for every valve
    [effects.NAME]     effects of section 6 switched on for every valve, with their parameters
    [parameters.NAME]  a parameter drawn from a distribution (normal, truncnormal, uniform,
                       lognormal, triangular, choice)
    [table]            a table of measured valves (CSV or Parquet), one valve a row
    [grid]             parameters stepped over listed values (Cartesian product)
    [simulation]       controller mode, timestep
    [characterise.*]   bandwidth, bode, step_loss, diagnosis
    [output]           format, chunk_size, dir

Every key, unit and default is in docs/studies/README.md. `load_study` reads and
validates the whole file before any work: a mistake is one `Valve2dError` line
naming the file, the table and key, the value and its unit.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from .. import parameters as _parameters
from ..commands import check_amplitude, check_frequency
from ..effects import VOCABULARY, Effect
from ..errors import Valve2dError
from ..parameters import (
    PARAMETER_SETS,
    ValveParameters,
    load_parameter_file,
    parameter_names,
)

DISTRIBUTIONS = {
    # name: (required keys (alternatives separated by |), optional keys)
    "normal": (("sd|sd_rel",), ("mean",)),
    "truncnormal": (("sd|sd_rel",), ("mean", "low", "high")),
    "uniform": (("low|tol|tol_rel",), ("high", "mean")),
    "lognormal": (("sd_log",), ("median",)),
    "triangular": (("low", "high"), ("mode",)),
    "choice": (("values",), ("weights",)),
}
SAMPLINGS = ("random", "latin-hypercube")
FORMATS = ("parquet", "csv")
MODES = ("pwm", "smooth")
DEFAULT_CHUNK_SIZE = 20
DEFAULT_BANDWIDTH_STROKES = (0.25, 1.0)
DEFAULT_STEP_LOSS_AMPLITUDES = (0.25, 0.5, 0.75, 1.0)
DEFAULT_STEP_LOSS_FREQUENCIES_HZ = (50.0, 100.0, 200.0)
DEFAULT_STEP_LOSS_RATE_FACTORS = (1.0, 2.0)
TABLE_LABEL_COLUMN = "valve"
TABLE_RECORDINGS_COLUMN = "recordings"
_INTEGER_PARAMETERS = ("N_0", "Z")


def unit(name: str) -> str:
    """The SI unit of a docs/physics.md section 5 parameter ('' if dimensionless)."""
    ranges = getattr(_parameters, "_RANGES", {})
    u = ranges.get(name, (None, None, ""))[2]
    return u


def _with_unit(value, name: str) -> str:
    u = unit(name)
    return f"{value!r} {u}" if u and u != "steps" and u != "teeth" else repr(value)


class _Where:
    """Error messages of one file: `file: [table] key = value unit: problem`."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, table: str, problem: str, key: str | None = None, value=None, name: str | None = None):
        head = f"{self.path}: [{table}]"
        if key is not None:
            shown = _with_unit(value, name) if name else repr(value)
            head += f" {key} = {shown}"
        raise Valve2dError(f"{head}: {problem}")

    def number(self, table: str, key: str, value, name: str | None = None, positive: bool = False,
               nonnegative: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(table, "must be a number" + (f" [{unit(name)}]" if name and unit(name) else ""),
                      key, value)
        v = float(value)
        if not math.isfinite(v):
            self.fail(table, "must be a finite number", key, value, name)
        if positive and not v > 0:
            self.fail(table, "must be positive", key, value, name)
        if nonnegative and v < 0:
            self.fail(table, "must not be negative", key, value, name)
        return v

    def integer(self, table: str, key: str, value, minimum: int = 0) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(table, "must be a whole number", key, value)
        if value < minimum:
            self.fail(table, f"must be at least {minimum}", key, value)
        return int(value)

    def string(self, table: str, key: str, value, choices=None) -> str:
        if not isinstance(value, str):
            self.fail(table, "must be a string", key, value)
        if choices is not None and value not in choices:
            self.fail(table, f"is not known (known: {', '.join(choices)})", key, value)
        return value

    def numbers(self, table: str, key: str, value, name: str | None = None) -> tuple[float, ...]:
        if not isinstance(value, list) or not value:
            self.fail(table, "must be a non-empty list of numbers", key, value)
        return tuple(self.number(table, key, v, name) for v in value)

    def keys(self, table: str, data: dict, known) -> None:
        if not isinstance(data, dict):
            self.fail(table, f"must be a table, not {data!r}")
        for k in data:
            if k not in known:
                self.fail(table, f"unknown key '{k}' (known: {', '.join(known)})")


# ---------------------------------------------------------------------------
# the parts of a study
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Distribution:
    """One parameter drawn from a distribution; `args` in the parameter's SI unit."""

    parameter: str
    kind: str
    args: tuple[tuple[str, object], ...]

    @property
    def arg(self) -> dict:
        return dict(self.args)

    def frozen(self):
        """The scipy.stats frozen distribution (choice: None, see `ppf`)."""
        from scipy import stats

        a = self.arg
        if self.kind == "normal":
            return stats.norm(a["mean"], a["sd"])
        if self.kind == "truncnormal":
            lo, hi = (a["low"] - a["mean"]) / a["sd"], (a["high"] - a["mean"]) / a["sd"]
            return stats.truncnorm(lo, hi, loc=a["mean"], scale=a["sd"])
        if self.kind == "uniform":
            return stats.uniform(a["low"], a["high"] - a["low"])
        if self.kind == "lognormal":
            return stats.lognorm(a["sd_log"], scale=a["median"])
        if self.kind == "triangular":
            width = a["high"] - a["low"]
            return stats.triang((a["mode"] - a["low"]) / width, loc=a["low"], scale=width)
        return None

    def ppf(self, u):
        """Inverse CDF at probabilities u in (0, 1)."""
        import numpy as np

        if self.kind == "choice":
            a = self.arg
            w = np.asarray(a["weights"], dtype=float)
            cdf = np.cumsum(w) / w.sum()
            idx = np.minimum(np.searchsorted(cdf, u, side="right"), len(cdf) - 1)
            return np.asarray(a["values"], dtype=float)[idx]
        return self.frozen().ppf(u)


@dataclass(frozen=True)
class TableSource:
    path: Path
    ignore: tuple[str, ...] = ()


@dataclass(frozen=True)
class BandwidthSpec:
    strokes: tuple[float, ...] = DEFAULT_BANDWIDTH_STROKES


@dataclass(frozen=True)
class BodeSpec:
    amplitudes: tuple[float, ...]
    frequencies_hz: tuple[float, ...]


@dataclass(frozen=True)
class StepLossSpec:
    amplitudes: tuple[float, ...] = DEFAULT_STEP_LOSS_AMPLITUDES
    frequencies_hz: tuple[float, ...] = DEFAULT_STEP_LOSS_FREQUENCIES_HZ
    rate_factors: tuple[float, ...] = DEFAULT_STEP_LOSS_RATE_FACTORS


@dataclass(frozen=True)
class DiagnosisSpec:
    recordings: str | None = None      # path template with {valve} / {index}; else the table's column
    quick: bool = True
    seed: int = 0


@dataclass(frozen=True)
class Characterisation:
    """What to measure on every valve, and how to simulate it."""

    mode: str = "pwm"
    dt: float | None = None
    bandwidth: BandwidthSpec | None = None
    bode: BodeSpec | None = None
    step_loss: StepLossSpec | None = None
    diagnosis: DiagnosisSpec | None = None

    def names(self) -> list[str]:
        return [n for n in ("bandwidth", "bode", "step_loss", "diagnosis") if getattr(self, n) is not None]


@dataclass(frozen=True)
class Study:
    path: Path
    name: str
    seed: int
    valves: int | None                       # draws per grid point (None: from the table, or 1)
    sampling: str
    base: ValveParameters                    # parameter set + params_file + [fixed]
    fixed: tuple[tuple[str, float], ...]
    effects: tuple[Effect, ...]
    distributions: tuple[Distribution, ...]
    table: TableSource | None
    grid: tuple[tuple[str, tuple[float, ...]], ...]
    characterisation: Characterisation
    output_format: str = "parquet"
    chunk_size: int = DEFAULT_CHUNK_SIZE
    output_dir: Path | None = None
    text: str = field(default="", repr=False, compare=False)


# ---------------------------------------------------------------------------
# reading
# ---------------------------------------------------------------------------
_TOP = ("study", "fixed", "effects", "parameters", "table", "grid", "simulation", "characterise", "output")


def load_study(path: str | Path) -> Study:
    """Read and validate a study file (see the module docstring)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise Valve2dError(f"{path}: cannot read the study file ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise Valve2dError(f"{path}: the study file is not UTF-8 text") from None
    if path.suffix.lower() != ".toml":
        raise Valve2dError(f"{path}: a study file must be TOML (.toml)")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise Valve2dError(f"{path}: not valid TOML: {exc}") from None
    return parse_study(data, path, text)


def parse_study(data: dict, path: Path, text: str = "") -> Study:
    w = _Where(path)
    for k in data:
        if k not in _TOP:
            raise Valve2dError(f"{path}: unknown table [{k}] (known: {', '.join(_TOP)})")
    head = data.get("study", {})
    w.keys("study", head, ("name", "seed", "valves", "sampling", "base", "params_file"))
    name = w.string("study", "name", head.get("name", path.stem))
    seed = w.integer("study", "seed", head.get("seed", 0))
    valves = head.get("valves")
    if valves is not None:
        valves = w.integer("study", "valves", valves, minimum=1)
    sampling = w.string("study", "sampling", head.get("sampling", "random"), SAMPLINGS)
    base_name = w.string("study", "base", head.get("base", "paper"), tuple(PARAMETER_SETS))
    base = PARAMETER_SETS[base_name]
    if "params_file" in head:
        pf = _relative(path, w.string("study", "params_file", head["params_file"]))
        base = load_parameter_file(pf, base=base)

    claimed: dict[str, str] = {}      # parameter -> the table that sets it

    def claim(pname: str, where: str):
        if pname not in parameter_names():
            w.fail(where, f"'{pname}' is not a parameter of docs/physics.md section 5 "
                          f"(known: {', '.join(parameter_names())})")
        if pname in claimed:
            w.fail(where, f"{pname} is already set in [{claimed[pname]}]; a parameter is set in one place")
        claimed[pname] = where

    fixed_data = data.get("fixed", {})
    w.keys("fixed", fixed_data, parameter_names())
    fixed = []
    for pname, value in fixed_data.items():
        claim(pname, "fixed")
        fixed.append((pname, w.number("fixed", pname, value, pname)))
    try:
        base = base.replace(**dict(fixed))
    except Valve2dError as exc:
        raise Valve2dError(f"{path}: [fixed] {exc}") from None

    effects = _effects(w, data.get("effects", {}))
    distributions = tuple(_distribution(w, pname, spec, base, claim)
                          for pname, spec in _table(w, "parameters", data.get("parameters", {})).items())
    table = None
    if "table" in data:
        t = data["table"]
        w.keys("table", t, ("path", "ignore"))
        if "path" not in t:
            w.fail("table", "needs path = \"FILE.csv\" or \"FILE.parquet\"")
        tpath = _relative(path, w.string("table", "path", t["path"]))
        if tpath.suffix.lower() not in (".csv", ".parquet"):
            w.fail("table", "must be a .csv or .parquet file", "path", t["path"])
        ignore = t.get("ignore", [])
        if not isinstance(ignore, list) or not all(isinstance(s, str) for s in ignore):
            w.fail("table", "must be a list of column names", "ignore", ignore)
        table = TableSource(tpath, tuple(ignore))
    grid = []
    for pname, values in _table(w, "grid", data.get("grid", {})).items():
        claim(pname, "grid")
        vals = w.numbers("grid", pname, values, pname)
        if len(set(vals)) != len(vals):
            w.fail("grid", "lists a value twice", pname, list(values), pname)
        if pname in _INTEGER_PARAMETERS and any(v != round(v) for v in vals):
            w.fail("grid", "must be whole numbers", pname, list(values))
        grid.append((pname, vals))
    if valves is not None and table is not None:
        w.fail("study", "cannot be given with a [table]: the table's rows are the valves", "valves", valves)
    if valves is not None and not distributions:
        w.fail("study", "needs at least one [parameters.NAME] distribution to draw from", "valves", valves)
    if distributions and valves is None and table is None:
        w.fail("study", "needs valves = N (how many valves to draw)")
    if sampling == "latin-hypercube" and not distributions:
        w.fail("study", "needs [parameters.NAME] distributions", "sampling", sampling)
    characterisation = _characterisation(w, data, base)
    out = data.get("output", {})
    w.keys("output", out, ("format", "chunk_size", "dir"))
    fmt = w.string("output", "format", out.get("format", "parquet"), FORMATS)
    chunk = w.integer("output", "chunk_size", out.get("chunk_size", DEFAULT_CHUNK_SIZE), minimum=1)
    out_dir = _relative(path, w.string("output", "dir", out["dir"])) if "dir" in out else None
    return Study(path=path, name=name, seed=seed, valves=valves, sampling=sampling, base=base,
                 fixed=tuple(fixed), effects=effects, distributions=distributions, table=table,
                 grid=tuple(grid), characterisation=characterisation, output_format=fmt,
                 chunk_size=chunk, output_dir=out_dir, text=text)


def _relative(study_path: Path, name: str) -> Path:
    p = Path(name).expanduser()
    return p if p.is_absolute() else study_path.parent / p


def _table(w: _Where, name: str, data) -> dict:
    if not isinstance(data, dict):
        w.fail(name, f"must be a table, not {data!r}")
    return data


def _effects(w: _Where, data) -> tuple[Effect, ...]:
    out = []
    for ename, params in _table(w, "effects", data).items():
        where = f"effects.{ename}"
        if ename not in VOCABULARY:
            w.fail("effects", f"unknown effect '{ename}' (known: {', '.join(VOCABULARY)})")
        if not isinstance(params, dict):
            w.fail(where, f"must be a table of the effect's parameters, not {params!r}")
        for k, v in params.items():
            if k in VOCABULARY[ename].params:
                w.number(where, k, v)
        try:
            out.append(Effect(ename, dict(params)))
        except Valve2dError as exc:
            raise Valve2dError(f"{w.path}: [{where}] {exc}") from None
    return tuple(out)


def _distribution(w: _Where, pname: str, spec, base: ValveParameters, claim) -> Distribution:
    where = f"parameters.{pname}"
    claim(pname, where)
    if not isinstance(spec, dict):
        w.fail(where, f"must be a table with distribution = ..., not {spec!r}")
    if "distribution" not in spec:
        w.fail(where, f"needs distribution = one of {', '.join(DISTRIBUTIONS)}")
    kind = w.string(where, "distribution", spec["distribution"], tuple(DISTRIBUTIONS))
    required, optional = DISTRIBUTIONS[kind]
    allowed = ["distribution"] + [k for alt in required for k in alt.split("|")] + list(optional)
    w.keys(where, spec, allowed)
    for alt in required:
        given = [k for k in alt.split("|") if k in spec]
        if len(given) != 1:
            choices = " or ".join(alt.split("|"))
            w.fail(where, f"a {kind} distribution needs {choices}" if not given
                   else f"give only one of {', '.join(given)}")
    nominal = getattr(base, pname)
    if pname in _INTEGER_PARAMETERS and kind != "choice":
        w.fail(where, f"{pname} is a whole number: use distribution = \"choice\" or [grid]",
               "distribution", kind)
    a = {}
    if kind == "choice":
        values = w.numbers(where, "values", spec["values"], pname)
        if pname in _INTEGER_PARAMETERS and any(v != round(v) for v in values):
            w.fail(where, "must be whole numbers", "values", spec["values"])
        weights = spec.get("weights", [1.0] * len(values))
        weights = w.numbers(where, "weights", weights)
        if len(weights) != len(values):
            w.fail(where, f"must have one weight per value ({len(values)})", "weights", spec["weights"])
        if any(x < 0 for x in weights) or sum(weights) <= 0:
            w.fail(where, "must be non-negative and not all zero", "weights", spec["weights"])
        a = {"values": values, "weights": weights}
        return Distribution(pname, kind, tuple(a.items()))

    def num(key, **kw):
        return w.number(where, key, spec[key], pname, **kw)

    if kind in ("normal", "truncnormal"):
        a["mean"] = num("mean") if "mean" in spec else nominal
        if "sd" in spec:
            a["sd"] = num("sd", positive=True)
        else:
            rel = w.number(where, "sd_rel", spec["sd_rel"], positive=True)
            a["sd"] = rel * abs(a["mean"])
            if not a["sd"] > 0:
                w.fail(where, "gives sd = 0 (the mean is 0): give sd instead", "sd_rel", spec["sd_rel"])
        if kind == "truncnormal":
            lo_range, hi_range = _range(pname)
            a["low"] = num("low") if "low" in spec else lo_range
            a["high"] = num("high") if "high" in spec else hi_range
            if not a["low"] < a["high"]:
                w.fail(where, f"must be below high = {_with_unit(a['high'], pname)}", "low", a["low"], pname)
            if not (a["low"] <= a["mean"] <= a["high"]) and _truncated_mass(a) < 1e-6:
                w.fail(where, "leaves almost nothing of the normal between low and high", "mean",
                       a["mean"], pname)
    elif kind == "uniform":
        if "low" in spec:
            if "high" not in spec:
                w.fail(where, "a uniform distribution with low needs high")
            if "mean" in spec:
                w.fail(where, "give low and high, or mean with tol / tol_rel")
            a["low"], a["high"] = num("low"), num("high")
        else:
            if "high" in spec:
                w.fail(where, "a uniform distribution with high needs low")
            centre = num("mean") if "mean" in spec else nominal
            half = num("tol", positive=True) if "tol" in spec else \
                w.number(where, "tol_rel", spec["tol_rel"], positive=True) * abs(centre)
            a["low"], a["high"] = centre - half, centre + half
        if not a["low"] < a["high"]:
            w.fail(where, f"must be below high = {_with_unit(a['high'], pname)}", "low", a["low"], pname)
    elif kind == "lognormal":
        a["median"] = num("median", positive=True) if "median" in spec else nominal
        if not a["median"] > 0:
            w.fail(where, "needs a positive median (the nominal value is not)", "median", a["median"], pname)
        a["sd_log"] = w.number(where, "sd_log", spec["sd_log"], positive=True)
    elif kind == "triangular":
        a["low"], a["high"] = num("low"), num("high")
        a["mode"] = num("mode") if "mode" in spec else nominal
        if not a["low"] < a["high"]:
            w.fail(where, f"must be below high = {_with_unit(a['high'], pname)}", "low", a["low"], pname)
        if not (a["low"] <= a["mode"] <= a["high"]):
            w.fail(where, f"must lie in [low, high] = [{a['low']:g}, {a['high']:g}] {unit(pname)}", "mode",
                   a["mode"], pname)
    return Distribution(pname, kind, tuple(a.items()))


def _range(pname: str) -> tuple[float, float]:
    ranges = getattr(_parameters, "_RANGES", {})
    lo, hi, _ = ranges.get(pname, (-math.inf, math.inf, ""))
    return float(lo), float(hi)


def _truncated_mass(a: dict) -> float:
    from scipy import stats

    return float(stats.norm.cdf(a["high"], a["mean"], a["sd"]) - stats.norm.cdf(a["low"], a["mean"], a["sd"]))


def _characterisation(w: _Where, data: dict, base: ValveParameters) -> Characterisation:
    sim = data.get("simulation", {})
    w.keys("simulation", sim, ("mode", "dt"))
    mode = w.string("simulation", "mode", sim.get("mode", "pwm"), MODES)
    dt = None
    if "dt" in sim:
        dt = w.number("simulation", "dt", sim["dt"], positive=True)
        ratio = base.T / dt
        if abs(ratio - round(ratio)) > 1e-6 * ratio:
            w.fail("simulation", f"must divide the controller's sample period T = {base.T:g} s", "dt",
                   sim["dt"])
    ch = data.get("characterise", {})
    known = ("bandwidth", "bode", "step_loss", "diagnosis")
    w.keys("characterise", ch, known)
    if not ch:
        raise Valve2dError(f"{w.path}: nothing to characterise: give at least one of "
                           + ", ".join(f"[characterise.{k}]" for k in known))

    def amplitudes(where, key, values):
        out = w.numbers(where, key, values)
        for v in out:
            try:
                check_amplitude(v, "stroke")
            except Valve2dError:
                w.fail(where, "must be fractions of full stroke in (0, 1]", key, list(values))
        return tuple(sorted(set(out)))

    def frequencies(where, key, values):
        out = w.numbers(where, key, values)
        nyquist = 0.5 / base.T
        for v in out:
            try:
                check_frequency(v, nyquist)
            except Valve2dError:
                w.fail(where, f"must be frequencies in (0, {nyquist:g}) Hz (below the Nyquist limit 1/(2T))",
                       key, list(values))
        return tuple(sorted(set(out)))

    bandwidth = bode = step_loss = diagnosis = None
    if "bandwidth" in ch:
        b = ch["bandwidth"]
        w.keys("characterise.bandwidth", b, ("strokes",))
        strokes = amplitudes("characterise.bandwidth", "strokes", b["strokes"]) if "strokes" in b \
            else DEFAULT_BANDWIDTH_STROKES
        bandwidth = BandwidthSpec(strokes)
    if "bode" in ch:
        b = ch["bode"]
        w.keys("characterise.bode", b, ("amplitudes", "frequencies_hz"))
        for k in ("amplitudes", "frequencies_hz"):
            if k not in b:
                w.fail("characterise.bode", f"needs {k} = [...]")
        bode = BodeSpec(amplitudes("characterise.bode", "amplitudes", b["amplitudes"]),
                        frequencies("characterise.bode", "frequencies_hz", b["frequencies_hz"]))
    if "step_loss" in ch:
        s = ch["step_loss"]
        where = "characterise.step_loss"
        w.keys(where, s, ("amplitudes", "frequencies_hz", "rate_factors"))
        factors = DEFAULT_STEP_LOSS_RATE_FACTORS
        if "rate_factors" in s:
            factors = tuple(sorted({w.number(where, "rate_factors", v, positive=True)
                                    for v in w.numbers(where, "rate_factors", s["rate_factors"])}))
        step_loss = StepLossSpec(
            amplitudes(where, "amplitudes", s["amplitudes"]) if "amplitudes" in s else DEFAULT_STEP_LOSS_AMPLITUDES,
            frequencies(where, "frequencies_hz", s["frequencies_hz"]) if "frequencies_hz" in s
            else DEFAULT_STEP_LOSS_FREQUENCIES_HZ,
            factors)
    if "diagnosis" in ch:
        d = ch["diagnosis"]
        where = "characterise.diagnosis"
        w.keys(where, d, ("recordings", "quick", "seed"))
        rec = None
        if "recordings" in d:
            rec = w.string(where, "recordings", d["recordings"])
            try:
                rec.format(valve="v", index=0)
            except (KeyError, IndexError, ValueError):
                w.fail(where, "may only use the fields {valve} and {index}", "recordings", rec)
            rec = str(_relative(w.path, rec))
        quick = d.get("quick", True)
        if not isinstance(quick, bool):
            w.fail(where, "must be true or false", "quick", quick)
        diagnosis = DiagnosisSpec(rec, quick, w.integer(where, "seed", d.get("seed", 0)))
    return Characterisation(mode, dt, bandwidth, bode, step_loss, diagnosis)
