"""Generate the blind-diagnosis benchmark: synthetic campaigns with concealed truths.

Each case is one test campaign (sim/campaign.py: 14 recordings, 20 kHz, noise
0.3 % of full scale) on a valve whose truth differs from the nominal belief by
one hidden effect of docs/physics.md section 6, two of them, a wrong nominal
parameter (a recalibration), or nothing at all (a control). Every magnitude is
scaled so that, noise-free, the truth changes the signals by 1-5 % NRMSE (the
larger of theta and x, over the whole set): small enough to be concealed.

Layout (OUT defaults to benchmarks/blind/out/, git-ignored)::

    OUT/manifest.json            every case and its truth
    OUT/case_07/recordings/      the recording set the diagnosis sees
    OUT/case_07/truth.json       the truth, beside (never inside) the set

Usage::

    .venv/bin/python benchmarks/blind/generate.py [--out DIR] [--seed 1] [--cases 32]
"""
from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from valve2d.sim.campaign import campaign_signals, generate_campaign, scale_to_concealment, set_nrmse
from valve2d.sim.effects import Effect
from valve2d.sim.parameters import PAPER

HERE = Path(__file__).resolve().parent
DEFAULT_OUT = HERE / "out"
SINGLE_TARGET = (0.015, 0.045)     # wanted noise-free NRMSE change, one effect
PAIR_TARGET = (0.012, 0.030)       # per effect of a pair
ACCEPT = (0.010, 0.050)            # what a case must measure


@dataclass(frozen=True)
class Kind:
    """A way the truth can differ: how magnitude m > 0 maps to effects/recalibration."""

    name: str
    m0: float          # first guess of m
    m_max: float       # largest m (physical range)
    signed: bool = False
    choices: tuple = ()   # e.g. which sensor


def _exp_factor(m, sign):
    return math.exp(sign * m)


def truth_builder(kind: Kind, sign: float, choice: str | None):
    """m -> (effects, recalibration) for one kind of truth."""
    p = PAPER
    n = kind.name
    if n == "rotary_friction":
        return lambda m: ((Effect(n, {"T_f": m}),), None)
    if n == "load_torque":
        return lambda m: ((Effect(n, {"T_L": sign * m}),), None)
    if n == "detent_torque":
        return lambda m: ((Effect(n, {"T_d": m}),), None)
    if n == "coil_lag":
        return lambda m: ((Effect(n, {"tau_e": m}),), None)
    if n == "coupling_compliance":      # softer than nominal: k_t = k_t0/(1+m)
        return lambda m: ((Effect(n, {"k_t": p.k_t / (1.0 + m)}),), None)
    if n == "clearance_leakage":
        return lambda m: ((Effect(n, {"G_l": m}),), None)
    if n == "supply_pressure":
        return lambda m: ((Effect(n, {"p_s": p.p_s * _exp_factor(m, sign)}),), None)
    if n == "oil_compressibility":      # softer oil than the nominal 1.4 GPa
        return lambda m: ((Effect(n, {"bulk_modulus": p.bulk_modulus * math.exp(-m)}),), None)
    if n == "spool_friction":
        return lambda m: ((Effect(n, {"F_c": m}),), None)
    if n == "sensor_delay":
        return lambda m: ((Effect(n, {choice: m}),), None)
    if n == "sensor_gain":
        return lambda m: ((Effect(n, {choice: _exp_factor(m, sign)}),), None)
    if n.startswith("recal:"):
        param = n.split(":", 1)[1]
        nominal = getattr(p, param)
        return lambda m: ((), {param: nominal * _exp_factor(m, sign)})
    raise ValueError(n)


EFFECT_KINDS = [
    Kind("rotary_friction", 0.01, 1.0),
    Kind("load_torque", 0.01, 1.0, signed=True),
    Kind("detent_torque", 0.02, 1.0),
    Kind("coil_lag", 5e-5, 0.1),
    Kind("coupling_compliance", 5.0, 1e4),
    Kind("clearance_leakage", 3e-14, 1e-9),
    Kind("supply_pressure", 0.1, 2.0, signed=True),
    Kind("oil_compressibility", 2.0, 5.0),
    Kind("spool_friction", 100.0, 1e3),
    Kind("sensor_delay", 5e-5, 0.1, choices=("tau_x", "tau_theta")),
    Kind("sensor_gain", 0.03, 1.0, signed=True, choices=("k_x", "k_theta")),
]
# wrong nominal parameters; m is the log of the factor (C_d must stay <= 1)
RECAL_KINDS = [
    Kind("recal:J_g", 0.1, 0.6, signed=True),
    Kind("recal:h0", 0.1, 0.6, signed=True),
    Kind("recal:T_m", 0.1, 0.6, signed=True),
    Kind("recal:B_r", 0.1, 0.6, signed=True),
    Kind("recal:C_d", 0.1, 0.45, signed=True),
]
PAIR_EXCLUDED = {"oil_compressibility"}   # its visible regime is a self-excited oscillation


def case_plan(n_cases: int, seed: int) -> list[tuple[str, list[Kind]]]:
    """Categories and kinds of every case, interleaved so that the first few
    cases already cover every category (for score.py --cases N)."""
    if n_cases < 30:
        raise SystemExit("generate.py: at least 30 cases (--cases >= 30)")
    rng = np.random.default_rng(seed)
    n_none, n_two = max(4, round(n_cases * 0.15)), max(4, round(n_cases * 0.15))
    n_recal = max(len(RECAL_KINDS), round(n_cases * 0.28))
    n_one = n_cases - n_none - n_two - n_recal
    if n_one < len(EFFECT_KINDS):
        raise SystemExit(f"generate.py: {n_cases} cases cannot cover all {len(EFFECT_KINDS)} effects")
    ones = list(EFFECT_KINDS) + [EFFECT_KINDS[i] for i in rng.choice(len(EFFECT_KINDS), n_one - len(EFFECT_KINDS))]
    recals = list(RECAL_KINDS) + [RECAL_KINDS[i] for i in rng.choice(len(RECAL_KINDS), n_recal - len(RECAL_KINDS))]
    pair_pool = [k for k in EFFECT_KINDS if k.name not in PAIR_EXCLUDED]
    pairs = [(a, b) for i, a in enumerate(pair_pool) for b in pair_pool[i + 1:]]
    twos = [list(pairs[i]) for i in rng.choice(len(pairs), n_two, replace=False)]
    lists = {"none": [[] for _ in range(n_none)], "one": [[k] for k in ones],
             "two": twos, "recal": [[k] for k in recals]}
    for items in lists.values():
        rng.shuffle(items)
    plan, order = [], ["one", "recal", "none", "two"]
    while any(lists.values()):
        for cat in order:
            if lists[cat]:
                plan.append((cat, lists[cat].pop()))
    return plan


def _draw(kind: Kind, rng):
    sign = float(rng.choice([-1.0, 1.0])) if kind.signed else 1.0
    choice = str(rng.choice(kind.choices)) if kind.choices else None
    return sign, choice


def _first_guess(kind: Kind, rng) -> float:
    """The kind's typical magnitude times a random factor in [1/2, 2] (log-uniform),
    so that a magnitude hit at the first try is not a round number."""
    return min(kind.m0 * math.exp(rng.uniform(-math.log(2), math.log(2))), kind.m_max)


def _merge(parts):
    effects, recal = [], {}
    for eff, rec in parts:
        effects.extend(eff)
        recal.update(rec or {})
    return tuple(effects), recal


def conceal_case(category, kinds, rng, nominal, log):
    """Draw the hidden truth of one case; returns (effects, recal, kinds used, nrmse)."""
    if category == "none":
        return (), {}, [], {"theta": 0.0, "x": 0.0}
    if category in ("one", "recal"):
        pool = RECAL_KINDS if category == "recal" else EFFECT_KINDS
        others = [k for k in pool if k is not kinds[0]]
        candidates = [kinds[0]] + [others[i] for i in rng.permutation(len(others))]
        for kind in candidates:
            sign, choice = _draw(kind, rng)
            target = rng.uniform(*SINGLE_TARGET)
            builder = truth_builder(kind, sign, choice)
            found = scale_to_concealment(builder, target, _first_guess(kind, rng), nominal,
                                         m_max=kind.m_max, accept=ACCEPT)
            if found and ACCEPT[0] <= max(found[1].values()) <= ACCEPT[1]:
                effects, recal = builder(found[0])
                return effects, dict(recal or {}), [kind.name], found[1]
            log(f"  {kind.name}: no magnitude within its range gives a {target:.1%} NRMSE "
                f"change (none within {ACCEPT[0]:.0%}-{ACCEPT[1]:.0%} either); drawing another kind")
        raise RuntimeError("no kind could be concealed")
    # two effects: each scaled alone, then the pair measured together
    for attempt in range(6):
        if attempt >= 3:   # redraw the pair
            pool = [k for k in EFFECT_KINDS if k.name not in PAIR_EXCLUDED]
            kinds = [pool[i] for i in rng.choice(len(pool), 2, replace=False)]
        parts = []
        for kind in kinds:
            sign, choice = _draw(kind, rng)
            builder = truth_builder(kind, sign, choice)
            found = scale_to_concealment(builder, rng.uniform(*PAIR_TARGET), _first_guess(kind, rng),
                                         nominal, m_max=kind.m_max, accept=ACCEPT)
            if not found:
                break
            parts.append(builder(found[0]))
        if len(parts) != 2:
            continue
        effects, recal = _merge(parts)
        both = set_nrmse(campaign_signals(PAPER, effects, recal), nominal)
        if ACCEPT[0] <= max(both.values()) <= ACCEPT[1]:
            return effects, recal, [k.name for k in kinds], both
        log(f"  pair {[k.name for k in kinds]}: together {max(both.values()):.1%}, redrawing")
    raise RuntimeError("no concealed pair found")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output directory (default: %(default)s)")
    ap.add_argument("--seed", type=int, default=1, help="benchmark seed (default 1)")
    ap.add_argument("--cases", type=int, default=32, help="number of cases, >= 30 (default 32)")
    ap.add_argument("--noise-frac", type=float, default=0.003, help="noise sigma / full scale")
    args = ap.parse_args(argv)

    out = args.out.resolve()
    if out.exists():
        for old in out.glob("case_*"):
            shutil.rmtree(old)
    out.mkdir(parents=True, exist_ok=True)
    log = lambda msg: print(msg, flush=True)  # noqa: E731
    nominal = campaign_signals(PAPER)
    manifest = {"seed": args.seed, "noise_frac": args.noise_frac, "cases": []}
    t_start = time.monotonic()
    for index, (category, kinds) in enumerate(case_plan(args.cases, args.seed), start=1):
        case_seed = 1000 * args.seed + index
        rng = np.random.default_rng(case_seed)
        t0 = time.monotonic()
        effects, recal, used, nrmse = conceal_case(category, kinds, rng, nominal, log)
        name = f"case_{index:02d}"
        truth_path = out / name / "truth.json"
        generate_campaign(out / name / "recordings", effects=effects, recalibration=recal,
                          noise_frac=args.noise_frac, seed=case_seed, truth_path=truth_path,
                          extra_truth={"case": name, "case_seed": case_seed, "category": category,
                                       "kinds": used})
        truth = json.loads(truth_path.read_text())
        manifest["cases"].append(truth)
        what = ", ".join([f"{e.name}({', '.join(f'{k}={v:.4g}' for k, v in e.params.items())})"
                          for e in effects] + [f"{k}={v:.4g}" for k, v in recal.items()]) or "-"
        c = truth["concealment_nrmse"]
        log(f"{name} seed {case_seed} {category:5s} {what:60s} NRMSE theta {c['theta']:.2%} "
            f"x {c['x']:.2%}  ({time.monotonic() - t0:.1f} s)")
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    log(f"{len(manifest['cases'])} cases in {out} ({time.monotonic() - t_start:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
