"""The human report of a diagnosis: Markdown with PNG figures beside it.

Figures (matplotlib, Agg): recorded vs nominal vs fitted traces of the most
affected recordings, the residual map over amplitude x frequency before and
after, the first-harmonic (Bode) comparison per dwell, and the held-out scores
of the hypotheses.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..io import save_figure, write_text
from .describe import harmonics, steady_window
from .noise import MODEL_FORM_FLOOR, RECORDING_TOLERANCE, SET_TOLERANCE, Z_SIGNIFICANT
from .residuals import SIGNALS, predicted_on_grid

_UNITS = {"theta": ("deg", 180.0 / math.pi), "x": ("um", 1e6)}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _pct(v):
    return "-" if v is None or not math.isfinite(v) else f"{100 * v:.2f} %"


def _worst(outcome, n=3):
    ev = outcome.nominal_eval
    per = {}
    for (i, sig), b in ev.blocks.items():
        per[i] = max(per.get(i, 0.0), b.excess.excess_nrmse)
    return [i for i, _ in sorted(per.items(), key=lambda kv: -kv[1])[:n]]


def _signal_on_grid(tg, pred, sig, shift):
    return predicted_on_grid(tg, pred, sig, shift)


def plot_traces(outcome, path: Path) -> None:
    plt = _plt()
    picks = _worst(outcome)
    fig, axes = plt.subplots(2 * len(picks), 2, figsize=(12, 3.2 * len(picks) + 0.5), squeeze=False)
    fitted = outcome.final is not outcome.nominal
    for row, i in enumerate(picks):
        tg = outcome.targets[i]
        info = tg.info
        t = tg.t
        if info.kind == "sine" and info.frequency_hz:
            m = t >= t[-1] - 3.0 / info.frequency_hz
        else:
            m = np.ones_like(t, dtype=bool)
        for col, sig in enumerate(SIGNALS):
            ax, axr = axes[2 * row, col], axes[2 * row + 1, col]
            if sig not in tg.signals:
                ax.set_visible(False)
                axr.set_visible(False)
                continue
            unit, k = _UNITS[sig]
            nom = _signal_on_grid(tg, outcome.nominal_preds[i], sig, outcome.nominal_eval.shift)
            ax.plot(t[m] * 1e3, tg.recorded[sig][m] * k, color="0.55", lw=0.8, label="recorded")
            ax.plot(t[m] * 1e3, nom[m] * k, color="tab:blue", lw=1.2, label="nominal")
            r_nom = tg.band.apply(tg.recorded[sig] - nom)
            axr.plot(t[m] * 1e3, r_nom[m] * k, color="tab:blue", lw=1.0, label="recorded - nominal")
            if fitted:
                fit = _signal_on_grid(tg, outcome.final_preds[i], sig, outcome.final_eval.shift)
                ax.plot(t[m] * 1e3, fit[m] * k, color="tab:red", lw=1.2, ls="--", label="fitted")
                r_fit = tg.band.apply(tg.recorded[sig] - fit)
                axr.plot(t[m] * 1e3, r_fit[m] * k, color="tab:red", lw=1.0, label="recorded - fitted")
            ax.set_title(f"{info.label}: {sig}", fontsize=9)
            ax.set_ylabel(f"{sig} [{unit}]")
            axr.set_ylabel(f"residual < {tg.band.cutoff_hz:g} Hz [{unit}]", fontsize=8)
            axr.set_xlabel("t [ms]")
            if row == 0:
                ax.legend(fontsize=7, loc="upper right")
                axr.legend(fontsize=7, loc="upper right")
            for a in (ax, axr):
                a.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def _sine_grid(outcome):
    sines = [tg for tg in outcome.targets if tg.info.kind == "sine"]
    amps = sorted({round(tg.info.amplitude_frac, 3) for tg in sines})
    freqs = sorted({tg.info.frequency_hz for tg in sines})
    return sines, amps, freqs


def plot_residual_map(outcome, path: Path) -> bool:
    sines, amps, freqs = _sine_grid(outcome)
    if not sines:
        return False
    plt = _plt()
    evs = [("nominal", outcome.nominal_eval)]
    if outcome.final is not outcome.nominal:
        evs.append(("fitted", outcome.final_eval))
    fig, axes = plt.subplots(len(evs), 2, figsize=(10, 3.6 * len(evs)), squeeze=False)
    vmax = max(b.excess.nrmse for b in outcome.nominal_eval.blocks.values()) * 100
    for r, (name, ev) in enumerate(evs):
        for c, sig in enumerate(SIGNALS):
            ax = axes[r, c]
            grid = np.full((len(amps), len(freqs)), np.nan)
            for tg in sines:
                b = ev.blocks.get((tg.index, sig))
                if b is None:
                    continue
                grid[amps.index(round(tg.info.amplitude_frac, 3)), freqs.index(tg.info.frequency_hz)] = \
                    100 * b.excess.nrmse
            im = ax.imshow(grid, origin="lower", cmap="magma_r", vmin=0, vmax=vmax, aspect="auto")
            for a in range(len(amps)):
                for f in range(len(freqs)):
                    if np.isfinite(grid[a, f]):
                        ax.text(f, a, f"{grid[a, f]:.1f}", ha="center", va="center", fontsize=8,
                                color="white" if grid[a, f] > 0.6 * vmax else "black")
            ax.set_xticks(range(len(freqs)), [f"{f:g}" for f in freqs])
            ax.set_yticks(range(len(amps)), [f"{100 * a:.0f}" for a in amps])
            ax.set_xlabel("frequency [Hz]")
            ax.set_ylabel("amplitude [% stroke]")
            ax.set_title(f"{sig}: NRMSE [%] below {outcome.targets[0].band.cutoff_hz:g} Hz, {name}", fontsize=9)
            fig.colorbar(im, ax=ax, shrink=0.8)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return True


def bode_points(outcome):
    """First-harmonic response per dwell: {label: (f, amp, sig, recorded, nominal, fitted)} (complex)."""
    rows = []
    for tg in outcome.targets:
        info = tg.info
        if info.kind != "sine" or not info.frequency_hz:
            continue
        m = steady_window(info, tg.t)
        tw = tg.t[m]
        f = info.frequency_hz
        c_in = harmonics(tw, tg.inputs[m], f, 1)[1]
        if abs(c_in) == 0:
            continue
        for sig in tg.signals:
            rec = harmonics(tw, tg.band.apply(tg.recorded[sig])[m], f, 1)[1] / c_in
            nom = harmonics(tw, tg.band.apply(_signal_on_grid(tg, outcome.nominal_preds[tg.index], sig,
                                                              outcome.nominal_eval.shift))[m], f, 1)[1] / c_in
            fit = harmonics(tw, tg.band.apply(_signal_on_grid(tg, outcome.final_preds[tg.index], sig,
                                                              outcome.final_eval.shift))[m], f, 1)[1] / c_in
            rows.append((f, info.amplitude_frac, sig, info.experiment, rec, nom, fit))
    return rows


def plot_bode(outcome, path: Path) -> bool:
    rows = bode_points(outcome)
    if not rows:
        return False
    plt = _plt()
    fig, axes = plt.subplots(4, 2, figsize=(11, 10), sharex=True)
    amps = sorted({round(r[1], 2) for r in rows})
    colors = plt.cm.viridis(np.linspace(0, 0.9, len(amps)))
    fitted = outcome.final is not outcome.nominal
    lead = outcome.nominal.params.screw_lead
    for c, sig in enumerate(SIGNALS):
        norm = 1.0 if sig == "theta" else lead
        for a, col in zip(amps, colors):
            pts = sorted([r for r in rows if r[2] == sig and round(r[1], 2) == a], key=lambda p: p[0])
            if not pts:
                continue
            f = [p[0] for p in pts]
            rec = np.array([p[4] for p in pts]) / norm
            nom = np.array([p[5] for p in pts]) / norm
            fit = np.array([p[6] for p in pts]) / norm
            lab = (lambda what: f"{100 * a:.0f} % {what}") if c == 0 else (lambda what: None)
            axes[0, c].semilogx(f, 20 * np.log10(np.abs(rec)), "o", color=col, label=lab("recorded"))
            axes[0, c].semilogx(f, 20 * np.log10(np.abs(nom)), "--", color=col, label=lab("nominal"))
            axes[1, c].semilogx(f, np.degrees(np.angle(rec)), "o", color=col)
            axes[1, c].semilogx(f, np.degrees(np.angle(nom)), "--", color=col)
            axes[2, c].semilogx(f, 100 * (np.abs(rec / nom) - 1), "o", color=col)
            axes[3, c].semilogx(f, np.degrees(np.angle(rec / nom)), "o", color=col)
            if fitted:
                axes[0, c].semilogx(f, 20 * np.log10(np.abs(fit)), "-", color=col, label=lab("fitted"))
                axes[1, c].semilogx(f, np.degrees(np.angle(fit)), "-", color=col)
                axes[2, c].semilogx(f, 100 * (np.abs(fit / nom) - 1), "-", color=col)
                axes[3, c].semilogx(f, np.degrees(np.angle(fit / nom)), "-", color=col)
        what = "theta / u" if sig == "theta" else "x / (R tan(beta) u)"
        axes[0, c].set_title(f"{what}, first harmonic of every dwell", fontsize=9)
        axes[0, c].set_ylabel("gain [dB]")
        axes[1, c].set_ylabel("phase [deg]")
        axes[2, c].set_ylabel("gain vs nominal [%]")
        axes[3, c].set_ylabel("phase vs nominal [deg]")
        axes[3, c].set_xlabel("frequency [Hz]")
        for ax in axes[:, c]:
            ax.grid(alpha=0.3, which="both")
        axes[2, c].axhline(0, color="k", lw=0.6)
        axes[3, c].axhline(0, color="k", lw=0.6)
    axes[0, 0].legend(fontsize=6, ncol=3)
    fig.suptitle("markers: recorded; dashed: nominal; solid: fitted", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return True


def plot_hypotheses(result, path: Path) -> bool:
    table = result.get("hypotheses") or []
    if not table:
        return False
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 0.35 * len(table) + 1.2))
    names = [f"{t['stage']}: {t['hypothesis']}" for t in table]
    before = [t["heldout_score_before"] for t in table]
    after = [t["heldout_score"] for t in table]
    y = np.arange(len(table))
    ax.barh(y, before, color="0.8", label="held-out score before")
    ax.barh(y, after, color=["tab:green" if t["accepted"] else "tab:red" for t in table], height=0.5,
            label="after (green: accepted)")
    ax.axvline(1.0, color="k", lw=0.8, ls=":")
    ax.set_yticks(y, names, fontsize=8)
    ax.set_xscale("log")
    ax.set_xlabel("held-out score (reduced chi-square with model-form floor; ~1 = agrees)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return True


# ------------------------------------------------------------------ markdown
def _fmt(v, unit=""):
    if v is None:
        return "-"
    if isinstance(v, float) and (abs(v) >= 1e4 or (abs(v) < 1e-3 and v != 0)):
        s = f"{v:.4g}"
    else:
        s = f"{v:.4g}"
    return f"{s} {unit}".strip()


def write_report(outcome, path: Path, directory: str) -> list[Path]:
    """Write the Markdown report and its figures; returns the files written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    stem = path.stem
    res = outcome.result
    figs = {}
    f_tr = path.with_name(f"{stem}_traces.png")
    plot_traces(outcome, f_tr)
    figs["traces"] = f_tr
    f_map = path.with_name(f"{stem}_residual_map.png")
    if plot_residual_map(outcome, f_map):
        figs["map"] = f_map
    f_bode = path.with_name(f"{stem}_bode.png")
    if plot_bode(outcome, f_bode):
        figs["bode"] = f_bode
    f_h = path.with_name(f"{stem}_hypotheses.png")
    if plot_hypotheses(res, f_h):
        figs["hyp"] = f_h
    L = []
    verdict = res["verdict"]
    L.append(f"# Mismatch diagnosis: `{directory}`\n")
    L.append(f"**Verdict: `{verdict}`**" + (f" — {res['verdict_note']}" if res.get("verdict_note") else "") + "\n")
    L += _summary_lines(outcome)
    L.append("## 1. Is there a mismatch?\n")
    L += _mismatch_lines(outcome)
    if verdict != "no_mismatch":
        L.append("## 2. Where the residual lives\n")
        for sig, text in res["mismatch"].get("overview", {}).items():
            L.append(f"- {text}")
        L.append("")
        for e in res["mismatch"]["located"]:
            a0, a1 = (100 * v for v in e["amplitude_frac"])
            amp = f"{a0:.0f}" if abs(a1 - a0) < 0.5 else f"{a0:.0f}-{a1:.0f}"
            L.append(f"- **{e['signal']}**, {e['experiment']}, amplitude {amp} % stroke, "
                     f"band {e['band_hz'][0]:g}-{e['band_hz'][1]:g} Hz, "
                     f"cycle region: {e['cycle_region']}, share {100 * e['share']:.0f} %: {e['summary']}")
        L.append("")
        if "map" in figs:
            L.append(f"![residual map]({figs['map'].name})\n")
        L.append("## 3. What is left out\n")
        L += _hypothesis_lines(outcome)
    L.append("## Figures\n")
    L.append(f"Most affected recordings, recorded vs nominal{' vs fitted' if outcome.final is not outcome.nominal else ''} "
             f"(lower panels: residual below {outcome.targets[0].band.cutoff_hz:g} Hz):\n")
    L.append(f"![traces]({figs['traces'].name})\n")
    if "bode" in figs:
        L.append("First-harmonic response of every dwell (markers recorded, dashed nominal, solid fitted):\n")
        L.append(f"![bode]({figs['bode'].name})\n")
    if "hyp" in figs:
        L.append(f"![hypotheses]({figs['hyp'].name})\n")
    L += _cost_lines(res)
    write_text(path, "\n".join(L) + "\n")
    return [path, *figs.values()]


def _summary_lines(outcome):
    res = outcome.result
    kinds = {}
    for inf in outcome.infos:
        kinds[inf.kind] = kinds.get(inf.kind, 0) + 1
    nz = res["noise"]["sigma_per_sample"]
    L = [f"{len(outcome.infos)} recordings ({', '.join(f'{v} {k}' for k, v in kinds.items())}); nominal parameters "
         f"from {res['nominal']['params_from']}"
         + (f", nominal effects {', '.join(e['effect'] for e in res['nominal']['effects'])}"
            if res["nominal"]["effects"] else "") + ".",
         f"Noise estimated from the data (MAD of the 4th difference of the raw residual): "
         + ", ".join(f"{k} {_fmt(v, 'rad' if k == 'theta' else 'm')} per sample" for k, v in nz.items())
         + f"; common time shift of the nominal model {1e6 * (res['time_shift_s']['nominal'] or 0):.1f} us "
           f"(a nuisance, bounded by half a sample).", ""]
    return L


def _mismatch_lines(outcome):
    res = outcome.result
    ev = outcome.nominal_eval
    L = [f"Compared below f_c = {outcome.targets[0].band.cutoff_hz:g} Hz (half the PWM frequency 1/T, where "
         f"implementations legitimately differ in ripple), after the common time shift; the part of the residual "
         f"that noise explains is removed. A signal over the whole set is a mismatch above "
         f"{100 * SET_TOLERANCE:.2f} % excess NRMSE (two implementations each within the simulator's certified "
         f"{100 * MODEL_FORM_FLOOR:.1f} % can differ by sqrt(2) x {100 * MODEL_FORM_FLOOR:.1f} %), a single recording "
         f"above {100 * RECORDING_TOLERANCE:.0f} %, each only when also {Z_SIGNIFICANT:g} standard errors above "
         f"the noise. These follow from the certified accuracy and statistics, not from a campaign generator.\n",
         "| recording | theta NRMSE | theta noise | theta excess | x NRMSE | x noise | x excess |",
         "|---|---|---|---|---|---|---|"]
    for tg in outcome.targets:
        cells = [tg.info.label]
        for sig in SIGNALS:
            b = ev.blocks.get((tg.index, sig))
            if b is None:
                cells += ["-", "-", "-"]
            else:
                flag = " **!**" if b.excess.exceeds(RECORDING_TOLERANCE) else ""
                cells += [_pct(b.excess.nrmse), _pct(b.excess.noise_nrmse), _pct(b.excess.excess_nrmse) + flag]
        L.append("| " + " | ".join(cells) + " |")
    n = res["mismatch"]["nrmse"]
    ex = res["mismatch"]["excess_nrmse"]
    L.append("| **whole set** | " + " | ".join(
        f"{_pct(n.get(s))} | | {_pct(ex.get(s))}" if s in n else "- | - | -" for s in SIGNALS) + " |")
    L.append("")
    L.append(f"Unfiltered, unaligned NRMSE (docs/recordings.md definition on the raw signals): "
             + ", ".join(f"{k} {_pct(v)}" for k, v in res["mismatch"]["nrmse_raw"].items()) + ".")
    if res["mismatch"]["findings"]:
        L.append(f"\n{len(res['mismatch']['findings'])} finding(s) above tolerance: "
                 + "; ".join(f"{f['signal']} {f['scope']} {_pct(f['excess_nrmse'])}" for f in res["mismatch"]["findings"][:12])
                 + ("; ..." if len(res["mismatch"]["findings"]) > 12 else "") + ".\n")
    else:
        L.append("\nNo residual exceeds noise plus tolerance: the nominal model agrees with the recordings. "
                 "Nothing further is claimed.\n")
    return L


def _hypothesis_lines(outcome):
    res = outcome.result
    L = []
    if res.get("split"):
        L.append(f"Fit split: {', '.join(res['split']['fit'])}. Held out: {', '.join(res['split']['heldout'])}.\n")
    L.append("Every effect of docs/physics.md section 6 and a recalibration of J_g, T_m, B_r, h0, C_d was screened on a "
             "grid (50 us step, fit split), the most promising fitted by bounded least squares (25 us), and judged "
             "on the held-out recordings. Score: reduced chi-square with noise and the 0.5 % model-form floor "
             "(about 1 when the model agrees). Accepted when the held-out score drops by at least 0.5 per fitted "
             "parameter and by at least 20 % (first effect) / 30 % (second) of the excess still unexplained.\n")
    L.append("| stage | hypothesis | fitted | fit score | held-out before | held-out after | accepted | why |")
    L.append("|---|---|---|---|---|---|---|---|")
    for t in res.get("hypotheses", []):
        p = ", ".join(f"{k} = {_fmt(v)}" for k, v in t["params"].items())
        L.append(f"| {t['stage']} | {t['hypothesis']} | {p} | {_fmt(t['fit_score'])} | "
                 f"{_fmt(t['heldout_score_before'])} | {_fmt(t['heldout_score'])} | "
                 f"{'yes' if t['accepted'] else 'no'} | {t['why']} |")
    L.append("")
    entries = [("effect", e) for e in res.get("explanation", [])] + \
              [("recalibration", e) for e in res.get("recalibration", [])]
    if entries:
        L.append("### Explanation\n")
        for kind, e in entries:
            name = e.get("effect") or f"recalibration of {e.get('parameter')} (nominal {_fmt(e.get('nominal'))})"
            L.append(f"**{name}**: " + "; ".join(
                f"{k} = {_fmt(v)}, 95 % interval [{_fmt(e['interval95'][k][0])}, {_fmt(e['interval95'][k][1])}]"
                f" (statistical part [{_fmt(e['interval95_statistical'][k][0])}, "
                f"{_fmt(e['interval95_statistical'][k][1])}])"
                + ("" if e["identifiable"][k] else " — **not identifiable**") for k, v in e["params"].items()))
            f = e["fit"]
            L.append(f"\n- NRMSE (set, band-limited) {_pct(f['nrmse_before'])} -> {_pct(f['nrmse_after'])}; "
                     f"held-out {_pct(f['heldout_nrmse_before'])} -> {_pct(f['heldout_nrmse_after'])}")
            L.append(f"- evidence: {e['evidence']}")
            for n in e.get("notes", []):
                L.append(f"- note: {n}")
            for alt in e.get("equally_good", []):
                L.append(f"- **equally good**: {alt['hypothesis']} "
                         f"({', '.join(f'{k} = {_fmt(v)}' for k, v in alt['params'].items())}, held-out score "
                         f"{_fmt(alt['heldout_score'])}): these recordings cannot tell them apart")
            L.append("")
    if res.get("partial_explanation"):
        L.append("### Partial explanation (not enough to claim)\n")
        for e in res["partial_explanation"]:
            name = e.get("effect") or f"recalibration of {e.get('parameter')}"
            L.append(f"- {name}: {', '.join(f'{k} = {_fmt(v)}' for k, v in e['params'].items())}; "
                     f"NRMSE {_pct(e['fit']['nrmse_before'])} -> {_pct(e['fit']['nrmse_after'])}")
        L.append("")
    for d in res.get("discriminating_experiment", []):
        b = d["best"]
        if not b:
            continue
        if d["separable"]:
            L.append(f"**To tell {d['between'][0]} from {d['between'][1]}**: run a {b['experiment']}: the two fitted "
                     f"models predict {b['signal']} differing by {_pct(b['predicted_difference_nrmse'])} of its RMS, "
                     f"{b['difference_over_resolution']:.1f} x what noise and the model-form floor hide "
                     f"({d['candidates']} candidate experiments simulated).\n")
        else:
            L.append(f"**{d['between'][0]} vs {d['between'][1]}**: no candidate experiment ({d['candidates']} simulated) "
                     f"separates them beyond noise and model-form floor (best: {b['experiment']}, "
                     f"{b['difference_over_resolution']:.2f} x); a direct measurement of the parameter is needed.\n")
    if res["verdict"] == "unexplained":
        L.append("### Unexplained\n")
        L.append("No hypothesis of the vocabulary (nor two together) brings the residual down to noise on the "
                 "held-out recordings. Its signature is described in section 2; nothing else is claimed.\n")
        sug = res.get("suggestion", {})
        if sug.get("by_signal"):
            L.append(f"*Suggestion* ({sug['note']}):\n")
            for sig, s in sug["by_signal"].items():
                L.append(f"- {sig}: {s['signature']} removes {100 * s['share']:.0f} % of the residual energy; {s['detail']}")
            L.append("")
    if res.get("rejected"):
        L.append("### Rejected\n")
        for r in res["rejected"]:
            L.append(f"- {r['hypothesis']} (stage {r['stage']}): {r['why']}")
        L.append("")
    return L


def _cost_lines(res):
    t = res["timing"]
    return ["## Cost\n",
            f"Wall time {t['wall_s']:.1f} s, {t['rollouts']} rollouts ({t['simulated_steps']:,} integration steps, "
            f"{t['failed_rollouts']} numerically unstable and discarded), screening step {1e6 * t['screen_dt_s']:g} us, "
            f"fit step {1e6 * t['fit_dt_s']:g} us{', quick mode' if t['quick'] else ''}.\n"]


def write_json(result: dict, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text(path, json.dumps(result, indent=2, default=_jsonable) + "\n")
    return path


def _jsonable(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"not JSON serialisable: {type(v)}")
