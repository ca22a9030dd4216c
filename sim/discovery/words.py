"""A discovery in the engineer's words, and in the JSON of docs/recordings.md.

Every entry is labelled `"discovered": true` with its `port`, its `shape` (the
kind's shape family: linear, abs, square, signed_square, cubic, sign, tanh,
dead_zone, saturation, harmonic, periodic, lowpass, play) and its `term` (the
expression in the valve's symbols), so that a scorer compares port and shape
with a truth's; it never carries an `effect` name, so it is never read as a
vocabulary effect.
"""
from __future__ import annotations

import math

import numpy as np

from ..diagnosis.result import Discovered, FitFigures, rounded
from .library import port_scales
from .terms import KINDS, PORTS, VARIABLES, Term

# issue 8's names of the ports ("a torque on the rotor, a torque on the spool rotation, a force on
# the slide, a flow into the chamber, a term in the coupling, the map from a true to a measured signal")
PORT_FAMILY = {"rotor_torque": "rotor", "spool_torque": "spool_rotation", "slide_force": "slide",
               "chamber_flow": "chamber_flow", "coupling_torque": "coupling", "sensor_theta": "sensor",
               "sensor_x": "sensor"}
SIGN_LIKE = 0.1           # a tanh whose scale is below this share of |u|'s 90th percentile reads as sign(u)
_PREFIX = [(1e-9, "n"), (1e-6, "u"), (1e-3, "m"), (1.0, ""), (1e3, "k"), (1e6, "M")]


def eng(value: float, unit: str, digits: int = 3) -> str:
    """`value` [SI `unit`] with an SI prefix (N m -> mN m), angles in degrees, flows in L/min."""
    if unit == "rad":
        return f"{math.degrees(value):.{digits}g} deg"
    if unit == "rad/s":
        return f"{math.degrees(value):.{digits}g} deg/s"
    if unit == "m^3/s":
        return f"{value * 6e4:.{digits}g} L/min"
    if unit in ("", "-") or value == 0 or not math.isfinite(value):
        return f"{value:.{digits}g} {unit}".strip()
    mag = abs(value)
    scale, prefix = _PREFIX[0]
    for s, p in _PREFIX:
        if mag >= s:
            scale, prefix = s, p
    if " " in unit:          # "N m" -> "mN m"
        return f"{value / scale:.{digits}g} {prefix}{unit}"
    if unit in ("m", "N", "Pa", "s", "Hz"):
        return f"{value / scale:.{digits}g} {prefix}{unit}"
    return f"{value:.{digits}g} {unit}"


def shape_of(term: Term, u90: float) -> str:
    if term.kind == "tanh" and u90 > 0 and term.p1 < SIGN_LIKE * u90:
        return "sign"
    return term.shape


def _basis_unit(term: Term) -> str:
    var = VARIABLES[term.variable]
    u = PORTS[term.port].unit if term.variable == "measured" else var.unit
    powers = {"linear": u, "abs": u, "square": f"{u}^2", "signed_square": f"{u}^2", "cube": f"{u}^3",
              "deadzone": u, "saturation": u, "lowpass": u, "play": u}
    return powers.get(term.kind, "")


def _coefficient_words(term: Term) -> str:
    pu = PORTS[term.port].unit
    bu = _basis_unit(term)
    unit = pu if not bu else (f"{pu}/{bu}" if bu != pu else "")
    return f"{term.coefficient:.3g} {unit}".strip()


def term_words(term: Term, u90: float, params, merged_amplitude: float | None = None,
               frequency_sd_hz: float | None = None, signal_share: dict | None = None) -> str:
    """One sentence, e.g. 'a torque on the spool rotation of about -3.1 mN m * sign(theta')
    (Coulomb-like)'."""
    port = PORTS[term.port]
    var = VARIABLES[term.variable]
    scale = port_scales(params)[term.port]
    kind = term.kind
    sym = var.symbol if term.variable != "measured" else port.signal
    if kind == "sine" and term.variable != "time":
        A = merged_amplitude if merged_amplitude is not None else abs(term.coefficient)
        k = term.p1
        per = (f"{k:g} period(s) per tooth pitch ({k * params.Z:g} per turn)" if term.variable == "electrical_angle"
               else f"{k:g} period(s) per 2 pi of {sym}")
        return (f"{port.words} periodic in {var.words} {sym}, {per}: amplitude about {eng(A, port.unit)} "
                f"({100 * A / scale:.2g} % of the port's scale), phase {math.degrees(term.p2):.0f} deg")
    if kind == "sine" and term.variable == "time":
        A = merged_amplitude if merged_amplitude is not None else abs(term.coefficient)
        f = term.p1 / (2 * math.pi)
        sd = f" (+-{frequency_sd_hz:.2g} Hz)" if frequency_sd_hz else ""
        shown = ""
        if signal_share:
            shown = "; it shows in " + ", ".join(f"{s} as a line of {100 * v:.2g} % of its RMS"
                                                 for s, v in signal_share.items())
        return (f"{port.words} at a fixed frequency of {f:.5g} Hz{sd}, amplitude about {eng(A, port.unit)}"
                f"{'' if port.signal else f' ({100 * A / scale:.2g} % of the port scale)'}, its phase "
                f"a nuisance of each recording{shown}")
    if kind == "play":
        w = 2 * term.p1
        lead = "" if abs(term.coefficient - 1) < 0.15 else f"{term.coefficient:.2g} x "
        return (f"{port.words}: {lead}a play (backlash) of total width about {eng(w, port.unit)} in the "
                f"{port.signal} sensor (measured = play_b({port.signal}), b = {eng(term.p1, port.unit)})")
    if kind == "lowpass":
        return (f"{port.words}: the sensor reports {port.signal} through a first-order low-pass at about "
                f"{term.p1:.3g} Hz (weight {term.coefficient:.2g})")
    size = abs(term.coefficient) * float(np.max(np.abs(KINDS[kind].basis(np.array([u90]), term.p1, term.p2))))
    at = (f" ({eng(size, port.unit)} at the recordings' typical |{sym}| = {eng(u90, var.unit)}, "
          f"{100 * size / scale:.2g} % of the port's scale)" if u90 > 0 else "")
    if kind == "tanh":
        if shape_of(term, u90) == "sign":
            return (f"{port.words} of about {eng(term.coefficient, port.unit)} * sign({sym}) (Coulomb-like, "
                    f"smoothed over |{sym}| < {eng(term.p1, var.unit)})")
        return (f"{port.words} of about {eng(term.coefficient, port.unit)} * tanh({sym}/{eng(term.p1, var.unit)}) "
                f"(friction-like, saturating)")
    if kind == "deadzone":
        return (f"{port.words} acting beyond a dead band of total width {eng(2 * term.p1, var.unit)} in {var.words}: "
                f"{_coefficient_words(term)} * dz({sym}, {eng(term.p1, var.unit)}){at}")
    if kind == "saturation":
        words = (f"{port.words} of {_coefficient_words(term)} * clip({sym}, +-{eng(term.p1, var.unit)}) "
                 f"(saturating at {eng(abs(term.coefficient) * term.p1, port.unit)})")
        if term.port == "coupling_torque" and abs(term.coefficient + params.k_t) < 0.25 * params.k_t:
            words += (f": with the nominal k_t = {params.k_t:g} N m/rad the coupling then has a dead band of "
                      f"about {eng(2 * term.p1, 'rad')} between rotor and spool")
        return words
    shape = {"linear": f"proportional to {var.words} {sym}", "abs": f"proportional to |{sym}|",
             "square": f"proportional to {sym}^2", "signed_square": f"proportional to {sym}*|{sym}|",
             "cube": f"growing with the cube of {var.words}"}[kind]
    return f"{port.words} {shape}: about {_coefficient_words(term)} * {term.expression()}{at}"


# ------------------------------------------------------------------ JSON
def _amplitude_interval(a, b, intervals) -> dict:
    """95 % interval of A = hypot(a, b) from those of a and b (the delta method)."""
    sd = [(iv[1] - iv[0]) / 3.92 if all(map(math.isfinite, iv)) else math.inf for iv in intervals]
    A = math.hypot(a, b)
    s_a = math.hypot(a * sd[0], b * sd[1]) / A if A > 0 else math.inf
    return {"amplitude": [A - 1.96 * s_a, A + 1.96 * s_a]}


def _merge_pairs(result):
    """The discovered terms with each harmonic's sine and cosine merged into one term
    (amplitude, phase), and the knob indices behind each."""
    fit = result.fitted
    first = len(result.base.all_terms())
    terms = list(result.terms)
    knobs = {}
    for h, v, iv, st, ok in zip(fit.hypotheses, fit.values, fit.interval95, fit.interval95_statistical,
                                fit.identifiable):
        knobs.setdefault(h.index - first, []).append((h, v, iv, st, ok))
    out, used = [], set()
    for j, t in enumerate(terms):
        if j in used:
            continue
        if t.kind == "sine" and t.variable != "time":
            mate = next((k for k in range(j + 1, len(terms)) if k not in used and terms[k].kind == "sine"
                         and terms[k].variable == t.variable and terms[k].p1 == t.p1 and terms[k].port == t.port),
                        None)
            if mate is not None:
                used.add(mate)
                a, b = t.coefficient, terms[mate].coefficient     # a sin(u) + b cos(u) = A sin(u + phi)
                A = math.hypot(a, b)
                phi = math.atan2(b, a)
                pair = (knobs[j][0], knobs[mate][0])
                merged = t.with_values(coefficient=A, p2=phi)
                out.append((merged, {"amplitude": A, "phase": phi, "multiple": t.p1},
                            _amplitude_interval(a, b, [k[2] for k in pair]),
                            _amplitude_interval(a, b, [k[3] for k in pair]), all(k[4] for k in pair)))
                continue
        params, interval, stat = {}, {}, {}
        ok = True
        for h, v, iv, st, ident in knobs.get(j, []):
            name = "coefficient" if h.field_name == "coefficient" else KINDS[t.kind].inner[0]
            if t.kind == "sine" and t.variable == "time" and name == "coefficient":
                name = "amplitude"
            params[name] = v
            interval[name] = list(iv)
            stat[name] = list(st)
            ok = ok and ident
        for name, value in zip(KINDS[t.kind].inner, (t.p1, t.p2)):
            if name not in params and not (t.kind == "sine" and t.variable == "time" and name == "phase"):
                params[name] = value
        if t.kind == "sine" and t.variable == "time":
            params = {"amplitude": params.get("amplitude", t.coefficient), "frequency_hz": t.p1 / (2 * math.pi)}
        out.append((t, params, interval, stat, ok))
    return out


def _fit_figures(result) -> FitFigures:
    """What the discovered terms change, over the base model they were found on: NRMSE over
    every compared recording, over those that took no part in fitting (selection and
    test), over the test split alone; the selection split's scores."""
    b, f = result.evaluations["base"], result.evaluations["final"]

    def combined(ev):
        return ev.combined_nrmse() if ev is not None and ev.blocks else None

    return FitFigures(combined(b["all"]), combined(f["all"]), combined(b["heldout"]), combined(f["heldout"]),
                      combined(b["test"]), combined(f["test"]), b["all"].nrmse(), f["all"].nrmse(),
                      b["selection"].score, result.chosen.selection_score)


def _evidence(result) -> str:
    b, f = result.evaluations["base"]["all"], result.evaluations["final"]["all"]
    parts = []
    gains = []
    for key, blk in b.blocks.items():
        a = f.blocks.get(key)
        if a is not None:
            gains.append((blk.excess.excess_nrmse ** 2 - a.excess.excess_nrmse ** 2, key, blk, a))
    gains.sort(key=lambda g: -g[0])
    names = {i: result.targets_labels.get(i, str(i)) for (i, _s) in b.blocks}
    for g, (i, sig), blk, a in gains[:3]:
        if g > 0:
            parts.append(f"{sig} on {names[i]}: NRMSE {100 * blk.excess.nrmse:.2f} % -> {100 * a.excess.nrmse:.2f} % "
                         f"(noise {100 * blk.excess.noise_nrmse:.2f} %)")
    return "; ".join(parts)


def entries(result) -> list[Discovered]:
    """docs/recordings.md `explanation[]` entries of the discovered terms (empty if none)."""
    if not result.found:
        return []
    p = result.base.params
    out = []
    fig = _fit_figures(result)
    evidence = _evidence(result)
    chosen = result.chosen
    notes = ["values and intervals refitted on the fit and selection splits together" if result.final_fit is not None
             else "the refit on fit + selection failed to simulate: values from the fit split"]
    alts = ()
    if result.equally_good:
        first = len(result.base.all_terms())
        alts = tuple({"terms": [t.expression() for t in j.spec.all_terms()[first:]],
                      "ports": sorted({t.port for t in j.spec.all_terms()[first:]}),
                      "selection_score": rounded(j.selection_score),
                      "note": "as good on the selection recordings: these recordings cannot tell them apart"}
                     for j in result.equally_good)
    for term, params, interval, stat, ok in _merge_pairs(result):
        u90 = result.sizes.get(term.variable, 0.0)
        extra = {}
        if term.variable == "time" and chosen.periodic:
            line = next((ln for ln in result.lines if abs(ln["frequency_hz"] - term.p1 / (2 * math.pi)) < 1.0), None)
            extra = {"frequency_sd_hz": line.get("frequency_sd_hz") if line else None,
                     "signal_share": line["amplitude"] if line else None}
            if line and line.get("frequency_sd_hz"):
                interval["frequency_hz"] = [params["frequency_hz"] - 1.96 * line["frequency_sd_hz"],
                                            params["frequency_hz"] + 1.96 * line["frequency_sd_hz"]]
        words = term_words(term, u90, p, merged_amplitude=params.get("amplitude"), **extra)
        out.append(Discovered(
            port=term.port, port_family=PORT_FAMILY[term.port], shape=shape_of(term, u90), term=term.expression(),
            variable=term.variable, term_kind=term.kind, words=words, params=dict(params),
            interval95={k: (v[0], v[1]) for k, v in interval.items()},
            interval95_statistical={k: (v[0], v[1]) for k, v in stat.items()},
            identifiable={k: bool(ok) for k in params}, units=_units(term, params), evidence=evidence, fit=fig,
            judged=chosen.why, resembles=tuple(result.resembles), equally_good=alts, notes=tuple(notes)))
    return out


def _units(term, params) -> dict:
    out = {}
    for k in params:
        if k in ("coefficient",):
            bu = _basis_unit(term)
            pu = PORTS[term.port].unit
            out[k] = pu if not bu else (f"{pu}/{bu}" if bu != pu else "")
        elif k == "amplitude":
            out[k] = PORTS[term.port].unit
        elif k in ("frequency_hz", "corner_hz"):
            out[k] = "Hz"
        elif k == "phase":
            out[k] = "rad"
        elif k == "multiple":
            out[k] = ""
        else:
            var = VARIABLES[term.variable]
            out[k] = PORTS[term.port].unit if term.variable == "measured" else var.unit
    return out


def summary(result) -> dict:
    """The `discovery` section of the diagnosis JSON: what was searched and why the
    chosen terms were kept or nothing was."""
    first = len(result.base.all_terms())
    out = {
        "found": result.found,
        "note": result.note,
        "ports": result.ports,
        "residual_energy": {f"{s} ({e})": rounded(v, 3) for (s, e), v in result.energy.items()},
        "library_size": result.library_size,
        "lines": [{k: (rounded(v) if isinstance(v, float) else v) for k, v in ln.items()} for ln in result.lines],
        "candidate_models": result.models,
        "judged": [{"terms": [t.expression() for t in (j.spec.all_terms()[first:] if j.spec else ())],
                    "ports": j.port, "origin": j.origin, "parameters": j.n_params,
                    "fit_score": rounded(j.fit_score), "selection_score_before": rounded(j.selection_base),
                    "selection_score": rounded(j.selection_score), "accepted": j.accepted, "why": j.why}
                   for j in result.judged],
        "splits": {"fit": result.split_names["fit"], "selection": result.split_names["selection"],
                   "test": result.split_names["test"],
                   "note": "the engine's own splits: the terms are fitted on `fit`, chosen on `selection` and only "
                           "reported on `test`; the chosen model's values are refitted on fit and selection"},
        "remaining": [s.to_json() for s in result.remaining],
        "rollouts": result.rollouts,
        "simulated_steps": result.steps,
        "wall_s": rounded(result.wall_s, 3),
        "cpu_s": rounded(result.cpu_s, 3),
    }
    if result.found:
        out["model_file"] = model_file(result)
    return out


def model_file(result) -> dict:
    """The discovered model as a file `valve2d simulate --discovered FILE` replays."""
    from .model_file import FORMAT

    terms = []
    for term, params, interval, _stat, _ok in _merge_pairs(result):
        d = term.to_dict()
        d["interval95"] = {k: [rounded(v[0]), rounded(v[1])] for k, v in interval.items()}
        d["words"] = term_words(term, result.sizes.get(term.variable, 0.0), result.base.params,
                                merged_amplitude=params.get("amplitude"))
        if term.variable == "time":
            d["phase_note"] = "the phase is a nuisance of each recording; the file replays phase 0"
            d["phase"] = 0.0
        terms.append(d)
    base = result.base
    defaults = type(base.params)()
    changed = {k: v for k, v in base.params.to_dict().items() if getattr(defaults, k) != v}
    return {"format": FORMAT, "label": "discovered",
            "note": "terms found outside the vocabulary of docs/physics.md section 6 (section 12); "
                    "not vocabulary effects",
            "base": {"params": changed, "effects": [e.to_dict() for e in base.all_effects()],
                     "controller_mode": base.mode},
            "terms": terms}
