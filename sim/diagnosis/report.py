"""The human report of a diagnosis: Markdown with PNG figures beside it.

Nothing here computes a conclusion: every number comes from the diagnosis
(engine.py, its `Diagnosis` and the evaluations it keeps for the figures).
Figures (matplotlib, Agg, its warnings kept off stderr): recorded vs nominal
vs fitted traces of the most affected recordings, the residual map over
amplitude x frequency before and after, the first-harmonic (Bode) comparison
per dwell, and the selection scores of the hypotheses.

Every output is first written in full to a temporary file in its folder; only
when all of them are written are they renamed over their targets, so a
failing run leaves the earlier report, figures and JSON as they were.
"""
from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np

from .. import io as outputs
from ..report.plots import pyplot
from .describe import steady_window
from .noise import MODEL_FORM_FLOOR, RECORDING_TOLERANCE, SET_TOLERANCE
from .residuals import SIGNALS, UNITS, predicted_on_grid
from .result import pct as _pct
from .spectral import harmonics

__all__ = ["write_report", "write_json", "plot_traces", "plot_residual_map", "plot_bode", "plot_hypotheses",
           "bode_points", "pct"]

_PLOT_UNITS = {"theta": ("deg", 180.0 / math.pi), "x": ("um", 1e6)}


def pct(v, digits: int = 2) -> str:
    """A fraction as a percentage, two decimals (result.pct)."""
    return _pct(v, digits)


def _fmt(v, unit: str = "") -> str:
    if v is None or not isinstance(v, (int, float)) or not math.isfinite(v):
        return "-"
    return f"{v:.4g} {unit}".strip()


# ------------------------------------------------------------------ staged outputs
class _Staging:
    """Outputs staged one by one (sim/io.py `stage`: a temporary file in the target's
    folder, written in full), renamed over their targets together at the end (`commit`),
    or removed (`discard`) when anything failed."""

    def __init__(self):
        self.staged: list = []

    def text(self, path: Path, text: str) -> None:
        self.staged.append(outputs.stage(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8")))

    def figure(self, fig, path: Path) -> None:
        self.staged.append(outputs.stage(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110)))

    def commit(self) -> list[Path]:
        outputs.commit(*self.staged)
        return [s.path for s in self.staged]

    def discard(self) -> None:
        for s in self.staged:
            s.discard()


# ------------------------------------------------------------------ figures
def _worst(outcome, n=3):
    per = {}
    for (i, _sig), b in outcome.nominal_eval.blocks.items():
        per[i] = max(per.get(i, 0.0), b.excess.excess_nrmse)
    return [i for i, _ in sorted(per.items(), key=lambda kv: -kv[1])[:n]]


def _pred_of(outcome, preds, i):
    return preds[outcome.compared.index(i)]


def plot_traces(outcome, stage: _Staging, path: Path) -> bool:
    picks = _worst(outcome)
    if not picks:
        return False
    plt = pyplot()
    fig, axes = plt.subplots(2 * len(picks), 2, figsize=(12, 3.2 * len(picks) + 0.5), squeeze=False)
    fitted = outcome.final is not outcome.nominal
    for row, i in enumerate(picks):
        tg = outcome.targets[i]
        info = tg.info
        t = tg.grid
        m = t >= t[-1] - 3.0 / info.frequency_hz if info.periodic else np.ones_like(t, dtype=bool)
        for col, sig in enumerate(SIGNALS):
            ax, axr = axes[2 * row, col], axes[2 * row + 1, col]
            if sig not in tg.signals:
                ax.set_visible(False)
                axr.set_visible(False)
                continue
            unit, k = _PLOT_UNITS[sig]
            rec = tg.to_grid(tg.recorded[sig])
            nom = predicted_on_grid(tg, _pred_of(outcome, outcome.nominal_preds, i), sig, outcome.nominal_eval.shift)
            ax.plot(t[m] * 1e3, rec[m] * k, color="0.55", lw=0.8, label="recorded")
            ax.plot(t[m] * 1e3, nom[m] * k, color="tab:blue", lw=1.2, label="nominal")
            axr.plot(t[m] * 1e3, outcome.nominal_eval.blocks[i, sig].residual[m] * k, color="tab:blue", lw=1.0,
                     label="recorded - nominal")
            if fitted and (i, sig) in outcome.final_eval.blocks:
                fit = predicted_on_grid(tg, _pred_of(outcome, outcome.final_preds, i), sig, outcome.final_eval.shift)
                ax.plot(t[m] * 1e3, fit[m] * k, color="tab:red", lw=1.2, ls="--", label="fitted")
                axr.plot(t[m] * 1e3, outcome.final_eval.blocks[i, sig].residual[m] * k, color="tab:red", lw=1.0,
                         label="recorded - fitted")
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
    stage.figure(fig, path)
    plt.close(fig)
    return True


def _sine_grid(outcome):
    sines = [outcome.targets[i] for i in outcome.compared if outcome.targets[i].info.kind == "sine"]
    amps = sorted({round(tg.info.amplitude_frac, 3) for tg in sines})
    freqs = sorted({tg.info.frequency_hz for tg in sines})
    return sines, amps, freqs


def plot_residual_map(outcome, stage: _Staging, path: Path) -> bool:
    sines, amps, freqs = _sine_grid(outcome)
    if len(sines) < 2:
        return False
    plt = pyplot()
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
                if b is not None:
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
            ax.set_title(f"{sig}: NRMSE [%] below the band limit, {name}", fontsize=9)
            fig.colorbar(im, ax=ax, shrink=0.8)
    fig.tight_layout()
    stage.figure(fig, path)
    plt.close(fig)
    return True


def bode_points(outcome):
    """First-harmonic response per sine dwell: (f, amp, sig, experiment, recorded, nominal, fitted) (complex)."""
    rows = []
    for i in outcome.compared:
        tg = outcome.targets[i]
        info = tg.info
        if info.kind != "sine":
            continue
        m = steady_window(info, tg.grid)
        tw = tg.grid[m]
        f = info.frequency_hz
        c_in = harmonics(tw, tg.to_grid(tg.inputs)[m], f, 1)[1]
        if abs(c_in) == 0:
            continue
        for sig in tg.signals:
            def first(pred, shift, tg=tg, sig=sig, tw=tw, m=m, f=f, c_in=c_in):
                return harmonics(tw, tg.band.apply(predicted_on_grid(tg, pred, sig, shift))[m], f, 1)[1] / c_in
            rec = harmonics(tw, tg.band.apply(tg.to_grid(tg.recorded[sig]))[m], f, 1)[1] / c_in
            nom = first(_pred_of(outcome, outcome.nominal_preds, i), outcome.nominal_eval.shift)
            fit = first(_pred_of(outcome, outcome.final_preds, i), outcome.final_eval.shift)
            rows.append((f, info.amplitude_frac, sig, info.experiment, rec, nom, fit))
    return rows


def plot_bode(outcome, stage: _Staging, path: Path) -> bool:
    rows = bode_points(outcome)
    if not rows:
        return False
    plt = pyplot()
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
            rec, nom, fit = (np.array([p[k] for p in pts]) / norm for k in (4, 5, 6))
            lab = (lambda what, a=a: f"{100 * a:.0f} % {what}") if c == 0 else (lambda what: None)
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
    if axes[0, 0].get_legend_handles_labels()[0]:
        axes[0, 0].legend(fontsize=6, ncol=3)
    fig.suptitle("markers: recorded; dashed: nominal; solid: fitted", fontsize=9)
    fig.tight_layout()
    stage.figure(fig, path)
    plt.close(fig)
    return True


def plot_hypotheses(res: dict, stage: _Staging, path: Path) -> bool:
    """Selection scores before and after each judged hypothesis (only finite ones)."""
    table = [t for t in res.get("hypotheses") or []
             if isinstance(t.get("selection_score_before"), (int, float))
             and isinstance(t.get("selection_score"), (int, float))]
    if not table:
        return False
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 0.35 * len(table) + 1.2))
    names = [f"{t['stage']}: {t['hypothesis']}" for t in table]
    before = [t["selection_score_before"] for t in table]
    after = [t["selection_score"] for t in table]
    y = np.arange(len(table))
    ax.barh(y, before, color="0.8", label="selection score before")
    ax.barh(y, after, color=["tab:green" if t["accepted"] else "tab:red" for t in table], height=0.5,
            label="after (green: accepted)")
    ax.axvline(1.0, color="k", lw=0.8, ls=":")
    ax.set_yticks(y, names, fontsize=8)
    ax.set_xscale("log")
    ax.set_xlabel("selection score (reduced chi-square with model-form floor; ~1 = agrees)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    stage.figure(fig, path)
    plt.close(fig)
    return True


# ------------------------------------------------------------------ markdown
def write_report(outcome, path: Path, directory: str, json_path: Path | None = None) -> list[Path]:
    """Write the Markdown report, its figures, the discovered model beside it
    (`<report>_discovered.json`, docs/physics.md 12.7: the file `valve2d simulate
    --discovered` replays) when the discovery stage found one, and, with `json_path`,
    the docs/recordings.md JSON. All or nothing: every file is staged, and they are
    renamed over their targets only when all are written. Returns the files written."""
    path = Path(path)
    staging = _Staging()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            _render(outcome, path, directory, staging)
        res = outcome.result
        model = (res.get("discovery") or {}).get("model_file")
        if model is not None:
            staging.text(path.with_name(f"{path.stem}_discovered.json"), _json_text(model))
        if json_path is not None:
            staging.text(Path(json_path), _json_text(res))
        return staging.commit()
    except BaseException:
        staging.discard()
        raise


def _render(outcome, path, directory, stage):
    res = outcome.result
    stem = path.stem
    figs = {}
    if outcome.nominal_eval is not None and outcome.nominal_eval.blocks:
        for key, fn, name in (("traces", plot_traces, "traces"), ("map", plot_residual_map, "residual_map"),
                              ("bode", plot_bode, "bode")):
            target = path.with_name(f"{stem}_{name}.png")
            if fn(outcome, stage, target):
                figs[key] = target
    target = path.with_name(f"{stem}_hypotheses.png")
    if plot_hypotheses(res, stage, target):
        figs["hyp"] = target
    L = [f"# Mismatch diagnosis: `{directory}`\n",
         f"**Verdict: `{res['verdict']}`**" + (f" — {res['verdict_note']}" if res.get("verdict_note") else "") + "\n"]
    L += _summary_lines(outcome, res)
    L += _nuisance_lines(res)
    L.append("## 1. Is there a mismatch?\n")
    L += _mismatch_lines(outcome, res)
    if res["verdict"] not in ("no_mismatch", "not_testable"):
        L.append("## 2. Where the residual lives\n")
        for _sig, text in res["mismatch"].get("overview", {}).items():
            L.append(f"- {text}")
        L.append("")
        for e in res["mismatch"]["located"]:
            a0, a1 = (100 * v for v in e["amplitude_frac"])
            amp = f"{a0:.0f}" if abs(a1 - a0) < 0.5 else f"{a0:.0f}-{a1:.0f}"
            L.append(f"- **{e['signal']}**, {e['experiment']}, amplitude {amp} % stroke, "
                     f"band {e['band_hz'][0]:g}-{e['band_hz'][1]:g} Hz, "
                     f"cycle region: {e['cycle_region']}, share {100 * e['share']:.0f} %: {e['summary']}")
        if res["mismatch"].get("structure"):
            L.append("\nStructure of the nominal model's residual (what noise does not explain):\n")
            for s in res["mismatch"]["structure"]:
                L.append(f"- {s['signature']} — {pct(s['size_nrmse'])} of the signal RMS against noise "
                         f"{pct(s['noise_nrmse'])} (z = {_fmt(s['z'])})")
        L.append("")
        if "map" in figs:
            L.append(f"![residual map]({figs['map'].name})\n")
        L.append("## 3. What is left out\n")
        L += _hypothesis_lines(res)
    if res.get("discovery"):
        L += _discovery_lines(res)
    L.append("## Figures\n")
    if "traces" in figs:
        L.append("Most affected recordings, recorded vs nominal"
                 f"{' vs fitted' if outcome.final is not outcome.nominal else ''} "
                 "(lower panels: residual in the comparison band, nuisances removed):\n")
        L.append(f"![traces]({figs['traces'].name})\n")
    if "bode" in figs:
        L.append("First-harmonic response of every dwell (markers recorded, dashed nominal, solid fitted):\n")
        L.append(f"![bode]({figs['bode'].name})\n")
    if "hyp" in figs:
        L.append(f"![hypotheses]({figs['hyp'].name})\n")
    L += _cost_lines(res)
    stage.text(path, "\n".join(L) + "\n")
    return figs


def _summary_lines(outcome, res):
    kinds = {}
    for inf in outcome.infos:
        kinds[inf.kind] = kinds.get(inf.kind, 0) + 1
    rates = sorted({round(inf.sample_rate_hz) for inf in outcome.infos})
    L = [f"{len(outcome.infos)} recordings ({', '.join(f'{v} {k}' for k, v in kinds.items())}; sampled at "
         f"{', '.join(f'{r / 1e3:g}' for r in rates)} kHz); nominal parameters from {res['nominal']['params_from']}"
         + (f", nominal effects {', '.join(e['effect'] for e in res['nominal']['effects'])}"
            if res["nominal"]["effects"] else "") + ".", ""]
    if res.get("limitations"):
        L.append("What these recordings cannot show:\n")
        L += [f"- {x}" for x in res["limitations"]]
        L.append("")
    return L


def _nuisance_lines(res):
    L = ["## Measurement nuisances (never named as physics)\n",
         "Estimated jointly with every model comparison: a constant offset per recording and signal, mains hum "
         "lines, the quantization step, the noise spectrum (docs/recordings.md section 2).\n",
         "| recording | signal | offset | hum | quantization | noise per sample | in band | spectrum | from |",
         "|---|---|---|---|---|---|---|---|---|"]
    for name, by in res["nuisances"].items():
        for sig, nz in by.items():
            u = UNITS[sig]
            hum = ", ".join(f"{h['frequency_hz']:g} Hz {h['amplitude']:.2g}" for h in nz.get("hum", [])) or "-"
            n = nz["noise"]
            L.append(f"| {name} | {sig} | {_fmt(nz['offset'], u)} | {hum} | {_fmt(nz.get('quantization_step'), u)} | "
                     f"{_fmt(n.get('sigma_per_sample'), u)} | {_fmt(n.get('sigma_in_band'), u)} | "
                     f"{n.get('spectrum', '-')} | {n.get('estimated_from', '-')} |")
    L.append("")
    for name, by in res.get("not_compared", {}).items():
        for sig, why in by.items():
            L.append(f"- **{name} {sig} not compared**: {why}.")
    for name, ct in res.get("command_timing", {}).items():
        L.append(f"- {name}: the input jumps at {', '.join(f'{1e3 * t:g} ms' for t in ct['ambiguous_jumps_s'])} within "
                 f"a sample interval that holds a controller instant; replayed as the controller reading the "
                 f"{', '.join(ct['controller_read'])} (estimated with the model; a nuisance of one controller "
                 f"period).")
    L.append("")
    return L


def _mismatch_lines(outcome, res):
    ev = outcome.nominal_eval
    if ev is None:
        return ["Nothing could be compared.\n"]
    L = [f"Compared below f_c = {outcome.targets[outcome.compared[0]].band.cutoff_hz:g} Hz (half the PWM frequency "
         f"1/T, where implementations legitimately differ in ripple), with the offsets and hum lines profiled out and "
         f"every frequency weighed by its own noise; the part of the residual "
         f"the noise spectrum explains is removed. A signal over the whole set is a mismatch above "
         f"{100 * SET_TOLERANCE:.2f} % excess NRMSE, a single recording above {100 * RECORDING_TOLERANCE:.0f} %, each "
         f"only when also significant against its noise; any structure above the simulator's certified "
         f"{100 * MODEL_FORM_FLOOR:.1f} % that noise does not explain is a mismatch too.\n",
         "| recording | theta NRMSE | theta noise | theta excess | x NRMSE | x noise | x excess |",
         "|---|---|---|---|---|---|---|"]
    for i in outcome.compared:
        tg = outcome.targets[i]
        cells = [tg.info.label + f" ({tg.info.name})"]
        for sig in SIGNALS:
            b = ev.blocks.get((i, sig))
            if b is None:
                cells += ["-", "-", "-"]
            else:
                flag = " **!**" if b.excess.exceeds(RECORDING_TOLERANCE) else ""
                cells += [pct(b.excess.nrmse), pct(b.excess.noise_nrmse), pct(b.excess.excess_nrmse) + flag]
        L.append("| " + " | ".join(cells) + " |")
    n = res["mismatch"]["nrmse"]
    ex = res["mismatch"]["excess_nrmse"]
    L.append("| **whole set** | " + " | ".join(
        f"{pct(n.get(s))} | | {pct(ex.get(s))}" if s in n else "- | - | -" for s in SIGNALS) + " |")
    L.append("")
    L.append("Unfiltered NRMSE (docs/recordings.md definition on the raw signals, nuisances included): "
             + ", ".join(f"{k} {pct(v)}" for k, v in res["mismatch"]["nrmse_raw"].items()) + ".")
    findings = res["mismatch"]["findings"]
    if findings:
        L.append(f"\n{len(findings)} finding(s) above tolerance: "
                 + "; ".join(f"{f['signal']} {f['scope']} {pct(f['excess_nrmse'])}" for f in findings[:12])
                 + ("; ..." if len(findings) > 12 else "") + ".\n")
    elif res["verdict"] == "no_mismatch":
        L.append("\nNo residual exceeds noise plus tolerance and none carries structure: the nominal model agrees "
                 "with the recordings. Nothing further is claimed.\n")
    return L


def _params_text(e):
    out = []
    for k, v in e["params"].items():
        iv = e["interval95"].get(k, [None, None])
        st = e["interval95_statistical"].get(k, [None, None])
        out.append(f"{k} = {_fmt(v)}, 95 % interval [{_fmt(iv[0])}, {_fmt(iv[1])}] (statistical part "
                   f"[{_fmt(st[0])}, {_fmt(st[1])}])" + ("" if e["identifiable"].get(k, True) else
                                                          " — **not identifiable**"))
    return "; ".join(out)


def _hypothesis_lines(res):
    L = []
    sp = res.get("splits") or {}
    if sp.get("fit"):
        L.append(f"Fit split (parameters fitted): {', '.join(sp['fit'])}. Selection split (hypotheses judged and "
                 f"chosen): {', '.join(sp['selection']) or '-'}. Test split (no part in any choice; the honest "
                 f"figure): {', '.join(sp['test']) or '-'}.\n")
        for note in sp.get("notes", []):
            L.append(f"- {note}")
        L.append("")
    L.append("Every effect of docs/physics.md section 6 and a recalibration of J_g, T_m, B_r, h0, C_d was screened on "
             "a grid (50 us step, fit split), the most promising fitted by bounded least squares (25 us), and judged "
             "on the selection split. Score: reduced chi-square with the noise spectrum and the 0.5 % model-form "
             "floor (about 1 when the model agrees; nothing is bought below 1). Accepted when the selection score "
             f"drops by at least {res['thresholds']['penalty_per_parameter']} per fitted parameter and by at least "
             "20 % (first effect) / 30 % (second) of the excess still unexplained.\n")
    L.append("| stage | hypothesis | fitted | fit score | selection before | selection after | accepted | why |")
    L.append("|---|---|---|---|---|---|---|---|")
    for t in res.get("hypotheses", []):
        p = ", ".join(f"{k} = {_fmt(v)}" for k, v in t["params"].items())
        L.append(f"| {t['stage']} | {t['hypothesis']} | {p} | {_fmt(t['fit_score'])} | "
                 f"{_fmt(t['selection_score_before'])} | {_fmt(t['selection_score'])} | "
                 f"{'yes' if t['accepted'] else 'no'} | {t['why']} |")
    L.append("")
    entries = [e for e in res.get("explanation", []) if not e.get("discovered")] + list(res.get("recalibration", []))
    found = [e for e in res.get("explanation", []) if e.get("discovered")]
    if found:
        L.append(f"{len(found)} term(s) discovered outside the vocabulary explain" + (" the rest" if entries else "")
                 + ": section 4 (labelled discovered; not effects of docs/physics.md section 6).\n")
    if entries:
        L.append("### Explanation\n")
        for e in entries:
            name = e.get("effect") or f"recalibration of {e.get('parameter')} (nominal {_fmt(e.get('nominal'))})"
            L.append(f"**{name}**: {_params_text(e)}")
            f = e["fit"]
            L.append(f"\n- NRMSE over the set {pct(f['nrmse_before'])} -> {pct(f['nrmse_after'])}; held out (not "
                     f"fitted) {pct(f['heldout_nrmse_before'])} -> {pct(f['heldout_nrmse_after'])}; **test split "
                     f"(no part in any choice) {pct(f['test_nrmse_before'])} -> {pct(f['test_nrmse_after'])}**")
            L.append(f"- evidence: {e['evidence']}")
            for n in e.get("notes", []):
                L.append(f"- note: {n}")
            for alt in e.get("equally_good", []):
                L.append(f"- **equally good**: {alt['hypothesis']} "
                         f"({', '.join(f'{k} = {_fmt(v)}' for k, v in alt['params'].items())}, selection score "
                         f"{_fmt(alt['selection_score'])}): these recordings cannot tell them apart")
            L.append("")
    if res.get("remaining"):
        L.append("### Remaining structure (not explained)\n")
        for s in res["remaining"]:
            if s["kind"] in ("parameter consistency", "law form"):    # not a residual's size against noise
                L.append(f"- {s['signature']} (z = {_fmt(s['z'])})")
                continue
            L.append(f"- {s['signature']} — {pct(s['size_nrmse'])} of the signal RMS against noise "
                     f"{pct(s['noise_nrmse'])} (z = {_fmt(s['z'])}); recordings {', '.join(s['recordings'])}")
        L.append("")
    if res.get("partial_explanation"):
        L.append("### Partial explanation (not enough to claim)\n")
        for e in res["partial_explanation"]:
            name = e.get("effect") or (f"discovered: {e['words']}" if e.get("discovered") else
                                       f"recalibration of {e.get('parameter')}")
            L.append(f"- {name}: {_params_text(e)}; NRMSE {pct(e['fit']['nrmse_before'])} -> "
                     f"{pct(e['fit']['nrmse_after'])}")
        L.append("")
    for d in res.get("discriminating_experiment", []):
        b = d["best"]
        if not b:
            continue
        if d["separable"]:
            L.append(f"**To tell {d['between'][0]} from {d['between'][1]}**: run a {b['experiment']}: the two fitted "
                     f"models predict {b['signal']} differing by {pct(b['predicted_difference_nrmse'])} of its RMS, "
                     f"{b['difference_over_resolution']:.1f} x what noise and the model-form floor hide "
                     f"({d['candidates']} candidate experiments simulated).\n")
        else:
            L.append(f"**{d['between'][0]} vs {d['between'][1]}**: no candidate experiment "
                     f"({d['candidates']} simulated) "
                     f"separates them beyond noise and model-form floor (best: {b['experiment']}, "
                     f"{b['difference_over_resolution']:.2f} x); a direct measurement of the parameter is needed.\n")
    if res["verdict"] == "unexplained":
        L.append("### Unexplained\n")
        L.append("No hypothesis of the vocabulary (nor two together) accounts for the residual on recordings that "
                 "took no part in choosing it. Its structure is listed above; nothing else is claimed.\n")
        sug = res.get("suggestion") or {}
        if sug.get("by_signal"):
            L.append(f"*Suggestion* ({sug['note']}):\n")
            for sig, s in sug["by_signal"].items():
                L.append(f"- {sig}: {s['signature']} removes {100 * s['share']:.0f} % of the residual energy; "
                         f"{s['detail']}")
            L.append("")
    if res.get("rejected"):
        L.append("### Rejected\n")
        for r in res["rejected"]:
            L.append(f"- {r['hypothesis']} (stage {r['stage']}): {r['why']}")
        L.append("")
    return L


def _discovery_lines(res):
    """Section 4: the discovery stage (docs/physics.md 12), from the JSON's `discovery` and
    the entries labelled discovered (claimed in `explanation`, else `discovery.candidate`)."""
    d = res["discovery"]
    L = ["## 4. Beyond the vocabulary: discovered terms\n"]
    if "ports" not in d:
        L.append(d.get("note", "") + "\n")
        return L
    L.append("Missing physics enters at a port; a port is searched when it can reach the residual "
             "(docs/physics.md 12.1). Each candidate's sensitivity is one rollout with a small coefficient on it, in "
             "the diagnosis's own comparison (band-limited, nuisances profiled out, every frequency weighed by the "
             "noise spectrum); the residual is regressed on them sparsely (STLSQ), the best few candidate models are "
             "refitted in rollouts on the fit split and judged on the selection split by the vocabulary's rule "
             "(the chi-square drop per fitted parameter); the chosen model is refitted on fit and selection, and the "
             "test split only reports.\n")
    s = d["splits"]
    L.append(f"Base: {d.get('base', 'the nominal model')}. Fit: {', '.join(s['fit'])}. Selection: "
             f"{', '.join(s['selection']) or '-'}. Test: {', '.join(s['test']) or '-'}.\n")
    L.append("| port | reach | score | why |")
    L.append("|---|---|---|---|")
    for p in d["ports"]:
        L.append(f"| {p['port']} | {100 * p['reach']:.0f} % | {p['score']:.2f} | {p['why']} |")
    L.append("")
    for ln in d.get("lines", []):
        L.append(f"- a line at {ln['frequency_hz']:.5g} Hz in {', '.join(ln['recordings'])} "
                 f"(not a harmonic of their commands, not mains)")
    L.append(f"\nLibrary: {d['library_size']} candidate terms; {len(d['candidate_models'])} candidate models from "
             f"the regression; {len(d['judged'])} refitted and judged:\n")
    if d["judged"]:
        L.append("| terms | ports | parameters | fit score | selection before | selection after | accepted | why |")
        L.append("|---|---|---|---|---|---|---|---|")
        for j in d["judged"]:
            L.append(f"| {'; '.join(j['terms']) or '-'} | {j['ports']} | {j['parameters']} | {_fmt(j['fit_score'])} | "
                     f"{_fmt(j['selection_score_before'])} | {_fmt(j['selection_score'])} | "
                     f"{'yes' if j['accepted'] else 'no'} | {j['why']} |")
        L.append("")
    claimed = [e for e in res.get("explanation", []) if e.get("discovered")]
    entries = claimed or d.get("candidate", [])
    if not entries:
        L.append(f"**Nothing discovered**: {d.get('note', '')}\n")
        return L
    L.append("### Discovered (outside the vocabulary: not an effect of docs/physics.md section 6)\n"
             if claimed else f"### Candidate (discovered, not claimed)\n\n{d.get('note', '')}\n")
    for e in entries:
        iv = "; ".join(f"{k} 95 % [{_fmt(v[0])}, {_fmt(v[1])}] {e['units'].get(k, '')}".rstrip()
                       for k, v in e["interval95"].items())
        L.append(f"**{e['words']}** — port `{e['port']}`, shape `{e['shape']}`, term `{e['term']}`; {iv}")
        f = e["fit"]
        L.append(f"\n- NRMSE over the set {pct(f['nrmse_before'])} -> {pct(f['nrmse_after'])}; held out (not "
                 f"fitted) {pct(f['heldout_nrmse_before'])} -> {pct(f['heldout_nrmse_after'])}; **test split "
                 f"(no part in any choice) {pct(f['test_nrmse_before'])} -> {pct(f['test_nrmse_after'])}**")
        L.append(f"- judged: {e['judged']}")
        L.append(f"- evidence: {e['evidence']}")
        for n in e.get("notes", []):
            L.append(f"- note: {n}")
        for r in e.get("resembles", []):
            L.append(f"- resembles `{r['effect']}` (correlation {r['correlation']:.2f} of their sensitivities); "
                     f"the vocabulary stage: {r['why_rejected']}")
        for a in e.get("equally_good", []):
            L.append(f"- **equally good**: {'; '.join(a['terms'])} at {', '.join(a['ports'])} (selection score "
                     f"{_fmt(a['selection_score'])}): {a['note']}")
        L.append("")
    if d.get("model_file"):
        L.append("The discovered model is written beside this report (`*_discovered.json`); "
                 "`valve2d simulate --discovered FILE` replays it.\n")
    rem = d.get("remaining", [])
    L.append("What the discovered model leaves: " + ("no structure the noise does not explain." if not rem else
                                                      "; ".join(f"{r['signature']} ({pct(r['size_nrmse'])} against "
                                                                f"noise {pct(r['noise_nrmse'])})" for r in rem))
             + "\n")
    return L


def _cost_lines(res):
    t = res["timing"]
    return ["## Cost\n",
            f"Wall time {t['wall_s']:.1f} s, {t['rollouts']} rollouts ({t['simulated_steps']:,} integration steps, "
            f"{t['failed_rollouts']} numerically unstable and discarded), "
            f"screening step {1e6 * t['screen_dt_s']:g} us, "
            f"fit step {1e6 * t['fit_dt_s']:g} us{', quick mode' if t['quick'] else ''}"
            + (f"; the discovery stage {t['discovery_s']:.1f} s of it, "
               f"{(res.get('discovery') or {}).get('rollouts', 0)} rollouts" if "discovery_s" in t else "")
            + ".\n"]


def _json_text(data) -> str:
    return json.dumps(outputs.jsonable(data), indent=2) + "\n"


def write_json(result, path: Path) -> Path:
    """Write the docs/recordings.md JSON (a dict, or a Diagnosis) atomically."""
    data = result.to_json() if hasattr(result, "to_json") else result
    return outputs.write_text(path, _json_text(data))
