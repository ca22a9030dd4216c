"""How well does the closest vocabulary effect imitate each out-of-vocabulary case?

For every OOV case of a generated rig benchmark (generate_rig.py), the noise-free set is
rebuilt from the case seed and its truth, and the vocabulary effects (or
recalibrations) that look most like the hidden term are fitted to it, one at a time,
by a one-dimensional search of their magnitude (golden section in log m). The result
is the NRMSE the best imitation leaves against the truth, next to the term's own size:
a ratio near 0 would mean the case cannot tell the term from vocabulary (a diagnosis
that names the effect would then be right for the wrong reason); the benchmark's OOV
cases should leave a clear share. It measures the generator, not the diagnosis.

Usage::

    .venv/bin/python benchmarks/blind/oov_imitation.py [--out DIR] [--seed 1]
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import generate_rig as g  # noqa: E402

# the vocabulary look-alikes of each term (kinds of generate_rig.py, with their sign/sensor)
LOOKALIKES = {
    "torque_harmonic": ["detent_torque", "recal:T_m"],
    "driver_saturation": ["voltage_drive", "recal:T_m", "recal:B_r"],
    "quadratic_drag": ["rotary_friction", "recal:B_r"],
    "spool_binding": ["spool_friction"],
    "supply_droop": ["supply_pressure", "recal:C_d"],
    "soft_centre": ["coupling_backlash", "coupling_compliance"],
    "sensor_hysteresis": ["sensor_delay", "coupling_backlash"],
    "sensor_cubic": ["sensor_gain"],
}


def best_imitation(kind: g.Kind, target, recs, model_form, sign: float, choice, rtol=g.SEARCH_RTOL):
    """min over m of the larger NRMSE of theta and x between the OOV truth and the kind at m."""
    def cost(log_m):
        try:
            sig = g.simulate_set(recs, kind.build(math.exp(log_m), sign, choice), model_form, rtol)
        except RuntimeError:
            return math.inf
        return max(g.set_nrmse(target, sig).values())

    lo, hi = (math.log(v) for v in kind.m_range)
    invphi = (math.sqrt(5) - 1) / 2
    a, b = lo, hi
    c, d = b - invphi * (b - a), a + invphi * (b - a)
    fc, fd = cost(c), cost(d)
    for _ in range(14):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - invphi * (b - a)
            fc = cost(c)
        else:
            a, c, fc = c, d, fd
            d = a + invphi * (b - a)
            fd = cost(d)
    return (math.exp(c), fc) if fc < fd else (math.exp(d), fd)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=g.DEFAULT_OUT)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    rows = []
    for index, (category, kinds) in enumerate(g.case_plan(args.seed), start=1):
        if category != "oov":
            continue
        truth_path = args.out / f"case_{index:02d}" / "truth.json"
        if not truth_path.exists():
            continue
        truth = json.loads(truth_path.read_text())
        _, recs, model_form, _ = g.case_setup(index, kinds, args.seed)
        hidden = g.Truth(oov={o["term"]: o["params"] for o in truth["oov"]})
        target = g.simulate_set(recs, hidden, model_form, g.SEARCH_RTOL)
        size = max(truth["concealment_nrmse"].values())
        term = truth["oov"][0]["term"]
        signal = truth["oov"][0]["params"].get("signal")
        for name in LOOKALIKES[term]:
            kind = g.ALL_KINDS[name]
            choice = signal if kind.choices and signal in kind.choices else (kind.choices[0] if kind.choices else None)
            best = min((best_imitation(kind, target, recs, model_form, s, choice) + (s,))
                       for s in ((1.0, -1.0) if kind.signed else (1.0,)))
            rows.append({"case": truth["case"], "term": term, "size": size, "lookalike": name,
                         "magnitude": best[0], "sign": best[2], "left": best[1], "share_left": best[1] / size})
            print(f"{truth['case']} {term:18s} size {size:.2%}  best {name:20s} m={best[0]:.3g} "
                  f"leaves {best[1]:.2%} ({best[1] / size:.0%} of it)", flush=True)
    (args.out / "oov_imitation.json").write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
