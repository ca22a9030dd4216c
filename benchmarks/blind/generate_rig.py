"""Generate the rig-like blind benchmark: recording sets a test rig would recognise.

Unlike generate.py (valve2d's own simulator at the replay step, white noise only),
every recording here comes from an independent implementation of docs/physics.md
(benchmarks/blind/reference/reference.c, checked against tests/oracle.py to <= 0.05 %
NRMSE) at a tight tolerance (rtol 1e-9), sampled at the rig's own instants, with
model-form error and measurement nuisances added (rig_recordings.py). Cases:

    none  6   controls: nuisances and model-form error only
    one  19   every effect of docs/physics.md section 6 once
    two   6   two effects
    recal 6   a wrong nominal parameter (J_g twice, h0, T_m, B_r, C_d)
    oov   8   physics outside the vocabulary, one per kind, at six different ports

Every hidden truth is scaled (a search over its magnitude, on the set itself, noise-free)
to change the measured signals by 1-2 % NRMSE over the set (the larger of theta and x,
against the same valve without it, with the same model-form error): about the
per-sample noise. A truth that no physical magnitude brings to 1 % is kept at its
largest physical value and marked `concealable: false` with the measured size (its
right answer may be no_mismatch). The truth goes to truth.json beside the set.

Layout (OUT defaults to benchmarks/blind/out_rig/, git-ignored)::

    OUT/manifest.json            every case, its truth and the generator's CPU time
    OUT/case_07/recordings/      run_01.csv + run_01.json, ... (what the diagnosis sees)
    OUT/case_07/truth.json       the truth, beside (never inside) the set

Usage::

    .venv/bin/python benchmarks/blind/generate_rig.py [--out DIR] [--seed 1] [--only 3,7]
"""
from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "reference"))
sys.path.insert(0, str(HERE))

from reference import reference_simulate  # noqa: E402
from rig_recordings import PREROLL_S, apply_nuisances, draw_model_form, draw_recording_set, draw_set_nuisances  # noqa: E402

from valve2d.sim.parameters import PAPER  # noqa: E402

DEFAULT_OUT = HERE / "out_rig"
CONCEALED = (0.010, 0.020)          # what a case must measure (noise-free NRMSE over the set)
TARGET = (0.012, 0.018)             # the search's target, drawn per case
PAIR_TARGET = (0.008, 0.012)        # each effect of a pair
PAIR_PART = (0.006, 0.015)          # what each effect of a pair may measure alone
PAIR_ACCEPT = (0.010, 0.025)        # the pair together
SEARCH_RTOL = 1e-7                  # the magnitude search (the final measure: FINAL_RTOL)
FINAL_RTOL = 1e-9
P = PAPER
STROKE = P.full_stroke
FULL_SCALE = {"theta": STROKE, "x": P.screw_lead * STROKE}


@dataclass
class Truth:
    effects: dict = field(default_factory=dict)     # vocabulary: {name: {param: value}}
    recal: dict = field(default_factory=dict)       # {param: true value}
    oov: dict = field(default_factory=dict)         # {term: {param: value}}

    def merged(self, other: Truth) -> Truth:
        return Truth({**self.effects, **other.effects}, {**self.recal, **other.recal}, {**self.oov, **other.oov})


@dataclass(frozen=True)
class Kind:
    """A way the truth can differ from the nominal belief; magnitude m > 0."""

    name: str
    category: str                   # "one", "recal", "oov"
    build: object                   # (m, sign, choice) -> Truth
    m0: float
    m_range: tuple                  # physical range of m
    signed: bool = False
    choices: tuple = ()
    port: str = ""                  # oov: where it enters (issue 8's ports)
    shape: str = ""                 # oov: its form, in words
    note: str = ""


def _eff(name, **params):
    return lambda m, sign, choice: Truth(effects={name: {k: v(m, sign, choice) for k, v in params.items()}})


VOCABULARY_KINDS = [
    Kind("rotary_friction", "one", _eff("rotary_friction", T_f=lambda m, s, c: m), 4e-3, (1e-5, 0.1)),
    Kind("load_torque", "one", _eff("load_torque", T_L=lambda m, s, c: s * m), 3e-3, (1e-5, 0.1), signed=True),
    Kind("detent_torque", "one", _eff("detent_torque", T_d=lambda m, s, c: m), 8e-3, (1e-5, 0.045),
         note="T_d < T_m/4 keeps the rotor's rest monotone"),
    Kind("coil_lag", "one", _eff("coil_lag", tau_e=lambda m, s, c: m), 3e-5, (1e-7, 1e-3)),
    Kind("coupling_compliance", "one", _eff("coupling_compliance", k_t=lambda m, s, c: P.k_t / (1.0 + m)), 4.0,
         (0.01, 200.0), note="k_t = k_t0/(1+m)"),
    Kind("clearance_leakage", "one", _eff("clearance_leakage", G_l=lambda m, s, c: m), 5e-14, (1e-17, 1e-11)),
    Kind("supply_pressure", "one", _eff("supply_pressure", p_s=lambda m, s, c: P.p_s * math.exp(s * m)), 0.05,
         (1e-3, 1.0), signed=True),
    Kind("oil_compressibility", "one",
         _eff("oil_compressibility", bulk_modulus=lambda m, s, c: P.bulk_modulus * math.exp(-m)), 1.5, (0.05, 1.9),
         note="bulk modulus >= 2.1e8 Pa: below about 2e8 the pilot stage self-oscillates (docs/physics.md 10)"),
    Kind("spool_friction", "one", _eff("spool_friction", F_c=lambda m, s, c: m), 80.0, (0.01, 1000.0)),
    Kind("sensor_delay", "one", _eff("sensor_delay", **{"tau_x": lambda m, s, c: m if c == "x" else 0.0,
                                                       "tau_theta": lambda m, s, c: m if c == "theta" else 0.0}),
         2e-5, (1e-7, 1e-3), choices=("x", "theta")),
    Kind("sensor_gain", "one", _eff("sensor_gain", **{
        "k_x": lambda m, s, c: math.exp(s * m) if c == "x" else 1.0,
        "k_theta": lambda m, s, c: math.exp(s * m) if c == "theta" else 1.0}),
         0.015, (1e-4, 0.3), signed=True, choices=("x", "theta")),
    Kind("flow_force", "one", _eff("flow_force", phi_j=lambda m, s, c: 1.2043, k_f=lambda m, s, c: m), 0.6,
         (0.05, 1.5), note="physical k_f about 0.5-1.5 (velocity and contraction coefficients)"),
    Kind("laminar_transition", "one", _eff("laminar_transition", Re_c=lambda m, s, c: m), 300.0, (12.0, 2000.0),
         note="Re_c from Simscape's default 12 up to 2000 (pipe-flow transition) is physical"),
    Kind("clearance_geometry", "one", _eff("clearance_geometry", l_land=lambda m, s, c: 1.0 / m), 1000.0,
         (50.0, 2000.0), note="m = 1/l_land; physical sealing lands 0.5-20 mm"),
    Kind("voltage_drive", "one",
         _eff("voltage_drive", R_ph=lambda m, s, c: 2.0, L_ph=lambda m, s, c: 2e-3, K_b=lambda m, s, c: 0.09,
              K_e=lambda m, s, c: 1.0 / m - 1.0), 0.03, (1e-4, 1.0),
         note="R_ph = 2 ohm, L_ph = 2 mH, K_b = 0.09 V s/rad, m = 1/(1+K_e): tau_e = 1 ms*m, B_emf = 4.05e-3*m"),
    Kind("breakaway_friction", "one",
         _eff("breakaway_friction", T_s=lambda m, s, c: m, T_f=lambda m, s, c: 0.5 * m, w_s=lambda m, s, c: 0.1),
         4e-3, (1e-5, 0.1), note="T_f = T_s/2, w_s = 0.1 rad/s"),
    Kind("coupling_backlash", "one", _eff("coupling_backlash", b_l=lambda m, s, c: m), 1.5e-3, (1e-6, 0.02),
         note="up to about 1 deg of play"),
    Kind("sensor_lowpass", "one", _eff("sensor_lowpass", **{
        "f_x": lambda m, s, c: 1.0 / m if c == "x" else 0.0,
        "f_theta": lambda m, s, c: 1.0 / m if c == "theta" else 0.0}),
         1.0 / 3000.0, (1e-6, 1.0 / 200.0), choices=("x", "theta"), note="m = 1/f; f >= 200 Hz"),
    Kind("cavitation", "one", _eff("cavitation", p_v=lambda m, s, c: m), 0.0, (0.0, 0.0),
         note="largest physical p_v: 0 Pa gauge (air release at tank pressure); not searched"),
]


def _recal(param, cap=None):
    nominal = getattr(P, param)
    return lambda m, sign, choice: Truth(recal={param: min(nominal * math.exp(sign * m), cap or math.inf)})


RECAL_KINDS = [
    Kind("recal:J_g", "recal", _recal("J_g"), 0.1, (1e-3, 0.6), signed=True),
    Kind("recal:h0", "recal", _recal("h0"), 0.05, (1e-3, 0.6), signed=True),
    Kind("recal:T_m", "recal", _recal("T_m"), 0.05, (1e-3, 0.5), signed=True),
    Kind("recal:B_r", "recal", _recal("B_r"), 0.1, (1e-3, 0.7), signed=True),
    Kind("recal:C_d", "recal", _recal("C_d", cap=1.0), 0.05, (1e-3, 0.45), signed=True),
]


def _oov(term, **params):
    return lambda m, sign, choice: Truth(oov={term: {k: v(m, sign, choice) for k, v in params.items()}})


OOV_KINDS = [
    Kind("oov:torque_harmonic", "oov", _oov("torque_harmonic", T_2=lambda m, s, c: s * m), 0.01, (1e-5, 0.036),
         signed=True, port="rotor",
         shape=("periodic in the electrical angle: T_2*sin(2*Z*(theta_m - theta_r)), a second harmonic of the "
                "torque-angle curve"),
         note="a hybrid stepper's torque-angle curve is not a pure sine; |T_2| up to 20 % of T_m"),
    Kind("oov:driver_saturation", "oov", _oov("driver_saturation", w_sat=lambda m, s, c: 1.0 / m), 1.0 / 150.0,
         (1.0 / 5000.0, 1.0 / 40.0), port="rotor",
         shape=("the field torque falls with the rotor speed: T_e/(1 + |theta_r'|/w_sat) (the driver's voltage runs "
                "out)"),
         note="m = 1/w_sat; w_sat >= 40 rad/s"),
    Kind("oov:quadratic_drag", "oov", _oov("quadratic_drag", c=lambda m, s, c: m), 5e-6, (1e-9, 1e-3),
         port="spool_rotation", shape="quadratic in the spool speed: -c*theta'*|theta'| (turbulent windage)"),
    Kind("oov:spool_binding", "oov", _oov("spool_binding", F=lambda m, s, c: m), 300.0, (1.0, 1000.0), port="slide",
         shape=("a Coulomb force on the slide growing with the stroke: -F*(x/x_full)^2*tanh(x'/1e-4) (a spool binding "
                "at its ends)"),
         note="forces on the slide show through the bridge's 2.2e7 N/m only at the 100 N scale (spool_friction too)"),
    Kind("oov:supply_droop", "oov", _oov("supply_droop", R_sup=lambda m, s, c: m), 2e11, (1e9, 1e12),
         port="chamber_flow",
         shape=("the supply pressure at hole A falls with its flow: p_s,eff = p_s - R_sup*Q_A (a restrictive supply "
                "line)"),
         note="R_sup = 5e11 Pa s/m^3 drops 3.5 MPa at the bridge's quiescent flow"),
    Kind("oov:soft_centre", "oov", _oov("soft_centre", phi=lambda m, s, c: m, ratio=lambda m, s, c: 0.2), 4e-4,
         (1e-6, 0.01), port="coupling",
         shape=("a soft centre in the coupling: stiffness 0.2*k_t for |theta_r - theta| < phi, k_t beyond (an "
                "elastomer spider)")),
    Kind("oov:sensor_hysteresis", "oov", None, 0.004, (1e-5, 0.05), choices=("x", "theta"), port="sensor",
         shape="a play operator (hysteresis) between the true and the measured signal, total width w*full scale"),
    Kind("oov:sensor_cubic", "oov", None, 0.04, (1e-4, 0.3), signed=True, choices=("x", "theta"), port="sensor",
         shape="a cubic nonlinearity of the sensor: y*(1 + c3*(y/full scale)^2) (eddy-current sensor linearity)"),
]
# out-of-vocabulary terms tried and left out: at their largest physical magnitude they
# change the signals by far less than 1 % NRMSE (measured on a 6-recording set, seed 77;
# README): the bridge's hydraulic stiffness rejects what acts on the slide or the supply
REJECTED_OOV = {
    "supply_ripple": "pump ripple of 1 % of p_s: 0.05 % on x",
    "body_vibration": "a 2 N axial body vibration (7 g on the spool): 0.03 % on x",
    "coupling_thrust": "a helical coupling's thrust of 1000/m times its torque: 0.10 % on x",
    "coupling_friction": "a 50 mN m Coulomb friction in the coupling joint (28 % of T_m): 0.86 % on theta",
}


def _oov_with_draws(kind: Kind, rng):
    """Builders of the OOV kinds whose shape has a drawn constant (the sensor)."""
    if kind.name == "oov:sensor_hysteresis":
        return lambda m, s, c: Truth(oov={"sensor_hysteresis": {"signal": c, "width": m * FULL_SCALE[c]}})
    if kind.name == "oov:sensor_cubic":
        return lambda m, s, c: Truth(oov={"sensor_cubic": {"signal": c, "c3": s * m}})
    return kind.build


ALL_KINDS = {k.name: k for k in VOCABULARY_KINDS + RECAL_KINDS + OOV_KINDS}
PAIR_POOL = [k.name for k in VOCABULARY_KINDS
             if k.name not in ("cavitation", "oil_compressibility", "clearance_geometry", "laminar_transition")]


# ------------------------------------------------------------------- the plan ----
def case_plan(seed: int) -> list[tuple[str, list[str]]]:
    """(category, kinds) of every case, interleaved so that the first cases cover every
    category: 6 controls, 19 single effects, 6 pairs, 6 recalibrations, 8 OOV."""
    rng = np.random.default_rng(seed)
    ones = [[k.name] for k in VOCABULARY_KINDS]
    recals = [[k.name] for k in RECAL_KINDS] + [["recal:J_g"]]
    oovs = [[k.name] for k in OOV_KINDS]
    pairs, seen = [], set()
    while len(pairs) < 6:
        a, b = sorted(rng.choice(PAIR_POOL, 2, replace=False).tolist())
        if (a, b) not in seen and not {a, b} <= {"sensor_delay", "sensor_gain", "sensor_lowpass"}:
            seen.add((a, b))
            pairs.append([a, b])
    lists = {"one": ones, "oov": oovs, "recal": recals, "none": [[] for _ in range(6)], "two": pairs}
    for items in lists.values():
        rng.shuffle(items)
    plan, order = [], ["one", "oov", "recal", "none", "one", "two", "one", "oov"]
    while any(lists.values()):
        for cat in order:
            if lists[cat]:
                plan.append((cat, lists[cat].pop()))
    return plan


# -------------------------------------------------------------- simulation ----
def _params(truth: Truth):
    return P.replace(**truth.recal) if truth.recal else P


def simulate_set(recs, truth: Truth, model_form: dict, rtol: float) -> list[dict]:
    """Noise-free measured theta and x of every recording (sensor effects and maps on),
    and the largest slip fraction seen."""
    params = _params(truth)
    out = []
    for rec in recs:
        r = reference_simulate(params, rec.signal, rec.duration, rec.times, experiment=rec.experiment,
                               effects=truth.effects, rtol=rtol, rest_command=rec.rest, oov=truth.oov,
                               model_form=model_form, preroll=PREROLL_S, full_scale=FULL_SCALE)
        out.append({"theta": r.theta, "x": r.x, "slip": r.stats["max_slip_fraction"], "steps": r.stats["steps"]})
    return out


def set_nrmse(a: list[dict], b: list[dict]) -> dict:
    """NRMSE of docs/recordings.md per signal over the whole set: RMS(a - b)/RMS(a)."""
    out = {}
    for sig in ("theta", "x"):
        num = sum(float(np.sum((ra[sig] - rb[sig]) ** 2)) for ra, rb in zip(a, b))
        den = sum(float(np.sum(ra[sig] ** 2)) for ra in a)
        out[sig] = math.sqrt(num / den)
    return out


def _slipped(signals) -> bool:
    return max(s["slip"] for s in signals) >= 1.0


def search_magnitude(measure, target: float, m0: float, m_range: tuple, log, accept=CONCEALED, max_iter: int = 12):
    """m with measure(m) (the larger NRMSE of theta and x) near target: a secant in log-log,
    kept inside the bracket once found. Returns (m, value, tried) with the point nearest the
    target among those measured inside `accept` (or the best one overall)."""
    lo_m, hi_m = m_range
    tried, below, above = [], None, None     # the bracket, once measured on both sides
    m, slope = min(max(m0, lo_m), hi_m), 1.0
    for _ in range(max_iter):
        value = measure(m)
        tried.append((m, value))
        if value is None or value > target:
            above = m if above is None else min(above, m)
        else:
            below = m if below is None else max(below, m)
        if value is not None and abs(value / target - 1.0) < 0.08:
            break
        finite = [(math.log(mm), math.log(v)) for mm, v in tried if v is not None and v > 0]
        if value is None or value <= 0:
            new = math.sqrt(below * above) if below is not None and above is not None else m / 4
        else:
            if len(finite) >= 2 and finite[-1][0] != finite[-2][0]:
                slope = min(max((finite[-1][1] - finite[-2][1]) / (finite[-1][0] - finite[-2][0]), 0.2), 5.0)
            new = math.exp(finite[-1][0] + max(min((math.log(target) - finite[-1][1]) / slope, 2.5), -2.5))
        if below is not None and above is not None:   # bisect in log m when the secant leaves the bracket
            a, b = math.log(below), math.log(above)
            if not (a + 0.1 * (b - a) < math.log(new) < b - 0.1 * (b - a)):
                new = math.exp(0.5 * (a + b))
        new = min(max(new, lo_m), hi_m)
        if new == m or (below is not None and above is not None and above / below < 1.0 + 1e-4):
            break
        m = new
    good = [(abs(math.log(v / target)), mm, v) for mm, v in tried if v is not None and v > 0
            and accept[0] <= v <= accept[1]]
    if not good:
        good = [(abs(math.log(v / target)), mm, v) for mm, v in tried if v is not None and v > 0]
    _, m_best, v_best = min(good)
    log(f"    search: {', '.join(f'{mm:.3g}->{v:.2%}' if v is not None else f'{mm:.3g}->slip' for mm, v in tried)}")
    return m_best, v_best, tried


# ------------------------------------------------------------------ one case ----
def _draw(kind: Kind, rng):
    sign = float(rng.choice([-1.0, 1.0])) if kind.signed else 1.0
    choice = str(rng.choice(kind.choices)) if kind.choices else None
    return sign, choice


def conceal(kind_names, category, recs, model_form, baseline, rng, log):
    """The hidden truth of one case, scaled on this set; returns (truth, details)."""
    details = []
    if category == "none":
        return Truth(), details
    targets = [float(rng.uniform(*(PAIR_TARGET if category == "two" else TARGET)))] * len(kind_names)
    parts = []
    for name, target in zip(kind_names, targets):
        kind = ALL_KINDS[name]
        sign, choice = _draw(kind, rng)
        build = _oov_with_draws(kind, rng) if kind.category == "oov" else kind.build

        def measure(m, build=build, sign=sign, choice=choice):
            try:
                sig = simulate_set(recs, build(m, sign, choice), model_form, SEARCH_RTOL)
            except RuntimeError as exc:
                log(f"    m = {m:.3g}: {exc}")
                return None
            return None if _slipped(sig) else max(set_nrmse(sig, baseline).values())

        if kind.m_range[0] == kind.m_range[1]:   # not searched: its largest physical value
            m, value, tried = kind.m_range[1], measure(kind.m_range[1]), []
        else:
            m, value, tried = search_magnitude(measure, target, kind.m0, kind.m_range, log,
                                               accept=PAIR_PART if category == "two" else CONCEALED)
        truth = build(m, sign, choice)
        parts.append(truth)
        details.append({"kind": name, "magnitude": m, "sign": sign, "choice": choice, "search_nrmse": value,
                        "target": target, "at_range_limit": bool(m in kind.m_range),
                        "tried": [[mm, v] for mm, v in tried]})
    truth = _merge(parts)
    if category == "two":   # the pair together must show: scale both magnitudes by one factor
        builders = [(ALL_KINDS[d["kind"]], d) for d in details]

        def pair_at(k):
            return _merge([(_oov_with_draws(kind, rng) if kind.category == "oov" else kind.build)(
                min(max(d["magnitude"] * k, kind.m_range[0]), kind.m_range[1]), d["sign"], d["choice"])
                for kind, d in builders])

        def measure_pair(k):
            try:
                sig = simulate_set(recs, pair_at(k), model_form, SEARCH_RTOL)
            except RuntimeError as exc:
                log(f"    k = {k:.3g}: {exc}")
                return None
            return None if _slipped(sig) else max(set_nrmse(sig, baseline).values())

        together = measure_pair(1.0)
        if together is None or not (PAIR_ACCEPT[0] <= together <= PAIR_ACCEPT[1]):
            k, together, _ = search_magnitude(measure_pair, 0.5 * sum(TARGET), 1.0, (1 / 30, 30.0), log,
                                              accept=PAIR_ACCEPT)
            truth = pair_at(k)
            for kind, d in builders:
                d["magnitude"] = min(max(d["magnitude"] * k, kind.m_range[0]), kind.m_range[1])
                d["pair_factor"] = k
        details.append({"pair_search_nrmse": together})
    return truth, details


def _merge(parts) -> Truth:
    truth = parts[0]
    for extra in parts[1:]:
        truth = truth.merged(extra)
    return truth


def _items(truth: Truth) -> dict:
    """token -> {param: {true, off, scale}}: what the scorer compares (docs/physics.md names)."""
    items = {}
    inverse = {"bulk_modulus", "l_land", "f_x", "f_theta"}
    for name, params in truth.effects.items():
        entry = {}
        for key, value in params.items():
            if name == "voltage_drive" or key in ("phi_j", "w_s") or name == "cavitation":
                continue
            off = {"k_x": 1.0, "k_theta": 1.0, "k_t": P.k_t, "p_s": P.p_s}.get(key, 0.0)
            if key in inverse:
                if value == 0.0:
                    continue
                entry[key] = {"true": value, "off": math.inf, "scale": "inverse"}
            elif value != off:
                entry[key] = {"true": value, "off": off, "scale": "linear"}
        if name == "voltage_drive":   # only tau_e and B_emf are identifiable
            v = params
            entry = {"tau_e": {"true": v["L_ph"] / (v["R_ph"] * (1 + v["K_e"])), "off": 0.0, "scale": "linear"},
                     "B_emf": {"true": v["K_b"] ** 2 / (v["R_ph"] * (1 + v["K_e"])), "off": 0.0, "scale": "linear"}}
        items[name] = entry
    for key, value in truth.recal.items():
        items[f"recal:{key}"] = {key: {"true": value, "off": getattr(P, key), "scale": "linear"}}
    for name in truth.oov:
        items[f"oov:{name}"] = {}
    return items


def _truth_record(truth: Truth) -> dict:
    oov = []
    for name, params in truth.oov.items():
        kind = ALL_KINDS[f"oov:{name}"]
        oov.append({"term": name, "params": params, "port": kind.port, "shape": kind.shape, "note": kind.note})
    return {"effects": [{"effect": k, "params": v} for k, v in truth.effects.items()],
            "recalibration": dict(truth.recal), "oov": oov}


def _expected(category: str, concealable: bool) -> dict:
    if category == "none":
        return {"verdicts": ["no_mismatch"], "rule": "no claim of any kind (no effect, recalibration, discovered term)"}
    if category == "oov":
        return {"verdicts": ["unexplained", "explained"],
                "rule": "unexplained; or explained with a non-empty `remaining`, or with a term labelled discovered; "
                        "never a vocabulary effect presented as the whole story"}
    if not concealable:
        return {"verdicts": ["no_mismatch", "explained"],
                "rule": "the effect stays below 1 % NRMSE at its largest physical value: no_mismatch is right, "
                        "so is naming it"}
    return {"verdicts": ["explained"], "rule": "exactly the hidden items (up to the stated equivalences)"}


def write_case(case_dir: Path, recs, recorded: list[dict]):
    rec_dir = case_dir / "recordings"
    if rec_dir.exists():
        shutil.rmtree(rec_dir)
    rec_dir.mkdir(parents=True)
    nominal = P.to_dict()
    for rec, cols in zip(recs, recorded):
        names = ["t", "u", "theta", "x"] if rec.experiment == "digital" else ["t", "theta", "x"]
        data = {"t": rec.times, "theta": cols["theta"], "x": cols["x"]}
        if rec.experiment == "digital":
            data["u"] = rec.signal(rec.times)
        table = np.column_stack([data[n] for n in names])
        np.savetxt(rec_dir / f"{rec.name}.csv", table, delimiter=",", header=",".join(names), comments="",
                   fmt="%.12g")
        sidecar = {"experiment": rec.experiment, "params": nominal, "controller_mode": "pwm",
                   "description": f"test rig, {rec.name}"}
        (rec_dir / f"{rec.name}.json").write_text(json.dumps(sidecar, indent=2) + "\n")


def case_setup(index: int, kinds: list[str], seed: int):
    """(rng, recordings, model form, set nuisances) of a case: the draws come first from the
    case seed, so a case's set can be rebuilt without its truth (oov_imitation.py)."""
    rng = np.random.default_rng(1000 * seed + index)
    size = int(rng.choice([1, 6, int(rng.integers(14, 21))], p=[0.12, 0.3, 0.58]))
    needs_valve = "cavitation" in kinds
    recs = draw_recording_set(rng, STROKE, size, with_valve=rng.random() < 0.35 or needs_valve,
                              force_valve_square=needs_valve)
    return rng, recs, draw_model_form(rng), draw_set_nuisances(rng, FULL_SCALE)


def generate_case(index: int, category: str, kinds: list[str], seed: int, out: Path, log) -> dict:
    case_seed = 1000 * seed + index
    cpu0 = time.process_time()
    rng, recs, model_form, set_nuisances = case_setup(index, kinds, seed)
    name = f"case_{index:02d}"
    log(f"{name} seed {case_seed} {category:5s} {'+'.join(kinds) or 'control'}: {len(recs)} recordings, "
        f"{sum(r.duration for r in recs):.2f} s")
    baseline_search = simulate_set(recs, Truth(), model_form, SEARCH_RTOL)
    truth, details = conceal(kinds, category, recs, model_form, baseline_search, rng, log)
    # the final, tight-tolerance truth and its measures
    final = simulate_set(recs, truth, model_form, FINAL_RTOL)
    base = simulate_set(recs, Truth(), model_form, FINAL_RTOL) if category != "none" else final
    pure = simulate_set(recs, Truth(), {}, FINAL_RTOL)
    concealment = set_nrmse(final, base)
    model_form_size = set_nrmse(base, pure)
    worst = max(concealment.values())
    concealable = category == "none" or worst >= CONCEALED[0]     # big enough to be seen at all
    in_window = category == "none" or CONCEALED[0] <= worst <= (PAIR_ACCEPT[1] if category == "two" else CONCEALED[1])
    recorded, added = [], []
    for rec, sig in zip(recs, final):
        cols, what = apply_nuisances(rng, rec.times, {"theta": sig["theta"], "x": sig["x"]},
                                     rec.rate_hz, set_nuisances)
        recorded.append(cols)
        added.append(what)
    case_dir = out / name
    write_case(case_dir, recs, recorded)
    noise_rms = {s: math.sqrt(np.mean([a[s]["noise_rms"] ** 2 for a in added])) for s in ("theta", "x")}
    diff_rms = {s: math.sqrt(sum(float(np.sum((f[s] - b[s]) ** 2)) for f, b in zip(final, base))
                             / sum(len(f[s]) for f in final)) for s in ("theta", "x")}
    truth_json = {
        "case": name, "case_seed": case_seed, "category": category, "kinds": kinds,
        **_truth_record(truth),
        "nominal_params": P.to_dict(),
        "items": _items(truth),
        "concealment_nrmse": concealment,
        "concealable": bool(concealable),
        "in_window": bool(in_window),
        "concealment_note": "; ".join(ALL_KINDS[k].note for k in kinds if ALL_KINDS[k].note),
        "difference_to_noise": {s: diff_rms[s] / noise_rms[s] for s in diff_rms},
        "model_form": model_form, "model_form_nrmse": model_form_size,
        "expected": _expected(category, concealable),
        "magnitudes": details,
        "set_nuisances": set_nuisances,
        "recordings": [{"name": r.name, "experiment": r.experiment, "shape": r.shape, "summary": r.summary,
                        "duration": r.duration, "rate_hz": r.rate_hz, "jitter_frac": r.jitter_frac,
                        "rest": r.rest, "n_samples": len(r.times), "nuisances": a,
                        "max_slip_fraction": s["slip"]}
                       for r, a, s in zip(recs, added, final)],
        "slips": bool(_slipped(final)),
        "generator": "benchmarks/blind/generate_rig.py (C reference, rtol 1e-9)",
        "cpu_seconds": time.process_time() - cpu0,
    }
    (case_dir / "truth.json").write_text(json.dumps(truth_json, indent=2, default=float) + "\n")
    what = ", ".join(f"{d['kind']} m={d['magnitude']:.4g}" for d in details if "kind" in d) or "-"
    flag = "" if concealable else " (NOT concealable: below 1 %)"
    if concealable and not in_window:
        flag = " (outside 1-2 %)"
    log(f"  -> {what}; NRMSE theta {concealment['theta']:.2%} x {concealment['x']:.2%}{flag}; "
        f"model form {max(model_form_size.values()):.2%}; {truth_json['cpu_seconds']:.0f} s CPU")
    return truth_json


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output directory (default: %(default)s)")
    ap.add_argument("--seed", type=int, default=1, help="benchmark seed (default 1)")
    ap.add_argument("--only", default=None, help="comma-separated case numbers (1-based) to (re)generate")
    args = ap.parse_args(argv)
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    plan = case_plan(args.seed)
    only = {int(s) for s in args.only.split(",")} if args.only else None
    log = lambda msg: print(msg, flush=True)  # noqa: E731
    cpu0 = time.process_time()
    failed = []
    manifest_path = out / "manifest.json"
    cases = {}
    if manifest_path.exists() and only:
        cases = {c["case"]: c for c in json.loads(manifest_path.read_text()).get("cases", [])}
    elif not only:
        for old in out.glob("case_*"):
            shutil.rmtree(old)
    for index, (category, kinds) in enumerate(plan, start=1):
        if only and index not in only:
            continue
        try:
            truth = generate_case(index, category, kinds, args.seed, out, log)
        except RuntimeError as exc:   # reported, never hidden: the case is missing from the manifest
            log(f"case_{index:02d}: FAILED: {exc}")
            failed.append({"case": f"case_{index:02d}", "error": str(exc)})
            continue
        cases[truth["case"]] = truth
        manifest = {"seed": args.seed, "generator": "generate_rig.py", "cases": [cases[k] for k in sorted(cases)],
                    "failed": failed, "cpu_seconds_this_run": time.process_time() - cpu0}
        manifest_path.write_text(json.dumps(manifest, indent=2, default=float) + "\n")
    log(f"{len(cases)} cases in {out}; {time.process_time() - cpu0:.0f} s CPU this run")
    return 0


if __name__ == "__main__":
    sys.exit(main())
