"""The study's summary: statistics, sensitivities, one figure, a Markdown table.

For every output (the `role == "output"` columns of `characterise.output_columns`:
bandwidths, Bode gains and phases, step-loss amplitudes) over the valves where it
is finite:

* statistics: mean, standard deviation, 5 / 50 / 95 % percentiles;
* sensitivities on every varied input (grid, table or drawn parameter):
  - SRC, the standardised regression coefficients: the least-squares fit of
    (y - mean y)/sd y on the inputs standardised the same way. With independent
    inputs SRC_j^2 is the share of var(y) that input j explains linearly, and the
    fit's R^2 says how much of var(y) a linear model explains at all (SRC means
    little when R^2 is low);
  - Spearman's rank correlation of y with each input (monotone, not only linear).

Written beside the results: `sensitivity.csv` (output, input, src, spearman, r2,
valves), `summary.png` (a histogram of every output above a bar chart of its
sensitivities) and `summary.md` (the table `format_summary` prints).
"""
from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .characterise import output_columns
from .store import atomic_write_bytes

_MIN_VALVES_FOR_SENSITIVITY = 3


@dataclass(frozen=True)
class OutputSummary:
    name: str
    unit: str
    valves: int                 # with a finite value
    missing: int
    mean: float
    sd: float
    p5: float
    p50: float
    p95: float
    r2: float                   # of the linear fit behind the SRC (NaN if none)
    src: dict                   # input -> SRC
    spearman: dict              # input -> rank correlation


@dataclass(frozen=True)
class Summary:
    outputs: list
    inputs: list
    figure: Path | None
    sensitivity_csv: Path | None
    markdown: Path | None
    text: str
    failures: int


def sensitivities(X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """(SRC per input, R^2, Spearman per input) of y on the columns of X (rows finite)."""
    from scipy.stats import spearmanr

    n, p = X.shape
    src = np.full(p, np.nan)
    rho = np.full(p, np.nan)
    r2 = math.nan
    if n < _MIN_VALVES_FOR_SENSITIVITY or p == 0:
        return src, r2, rho
    sx, sy = X.std(axis=0), y.std()
    if not sy > 0:
        return src, r2, rho
    for j in range(p):
        if sx[j] > 0:
            rho[j] = spearmanr(X[:, j], y).statistic
    keep = sx > 0
    if n > keep.sum() + 1 and keep.any():
        Xs = (X[:, keep] - X[:, keep].mean(axis=0)) / sx[keep]
        ys = (y - y.mean()) / sy
        coef, *_ = np.linalg.lstsq(Xs, ys, rcond=None)
        src[keep] = coef
        resid = ys - Xs @ coef
        r2 = float(1.0 - resid @ resid / (ys @ ys))
    return src, r2, rho


def summarise(table, study, vs, out: Path | None = None) -> Summary:
    """Statistics and sensitivities of a results table; files into `out` if given."""
    cols = [c for c in output_columns(study.characterisation) if c.role == "output"]
    failure = np.array([bool(f) for f in table.column("failure").to_pylist()])
    inputs = [name for name, values in vs.inputs.items() if np.unique(values).size > 1]
    X_all = np.column_stack([np.asarray(table.column(n).to_pylist(), dtype=float) for n in inputs]) \
        if inputs else np.empty((table.num_rows, 0))
    outs = []
    for c in cols:
        y_all = np.asarray(table.column(c.name).to_pylist(), dtype=float)
        ok = np.isfinite(y_all) & ~failure
        y = y_all[ok]
        if y.size:
            stats = (float(y.mean()), float(y.std(ddof=1)) if y.size > 1 else math.nan,
                     *(float(v) for v in np.percentile(y, [5, 50, 95])))
        else:
            stats = (math.nan,) * 5
        src, r2, rho = sensitivities(X_all[ok], y)
        outs.append(OutputSummary(c.name, c.unit, int(ok.sum()), int((~ok).sum()), *stats, r2,
                                  dict(zip(inputs, src.tolist())), dict(zip(inputs, rho.tolist()))))
    text = format_summary(outs, inputs, int(failure.sum()), table.num_rows)
    figure = csv_path = md = None
    if out is not None:
        out = Path(out)
        csv_path = _write_sensitivity_csv(outs, inputs, out / "sensitivity.csv")
        figure = plot_summary(outs, inputs, table, failure, out / "summary.png", study.name)
        md = out / "summary.md"
        atomic_write_bytes(md, f"# {study.name}\n\n{text}\n".encode())
    return Summary(outs, inputs, figure, csv_path, md, text, int(failure.sum()))


def _fmt(v: float) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v:.4g}"


def format_summary(outs, inputs, failures: int, n: int) -> str:
    lines = [f"{n} valves, {failures} failed" + (f"; inputs varied: {', '.join(inputs)}" if inputs else ""), "",
             "| output | valves with a value | mean | sd | 5 % | median | 95 % | largest SRC (Spearman) | R^2 |",
             "|---|---|---|---|---|---|---|---|---|"]
    for o in outs:
        top = "n/a"
        finite = {k: v for k, v in o.src.items() if math.isfinite(v)}
        if finite:
            k = max(finite, key=lambda name: abs(finite[name]))
            top = f"{k} {finite[k]:+.2f} ({_fmt(o.spearman.get(k, math.nan))})"
        name = f"{o.name} [{o.unit}]" if o.unit else o.name
        lines.append(f"| {name} | {o.valves}/{o.valves + o.missing} | {_fmt(o.mean)} | {_fmt(o.sd)} "
                     f"| {_fmt(o.p5)} | {_fmt(o.p50)} "
                     f"| {_fmt(o.p95)} | {top} | {_fmt(o.r2)} |")
    return "\n".join(lines)


def _write_sensitivity_csv(outs, inputs, path: Path) -> Path:
    fh = io.StringIO()
    w = csv.writer(fh)
    w.writerow(["output", "input", "src", "spearman", "r2", "valves"])
    for o in outs:
        for name in inputs:
            w.writerow([o.name, name, repr(o.src[name]), repr(o.spearman[name]), repr(o.r2), o.valves])
    atomic_write_bytes(path, fh.getvalue().encode())
    return path


def plot_summary(outs, inputs, table, failure, path: Path, title: str) -> Path:
    """Histogram of every output (mean and 5-95 % marked) above its sensitivity bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = max(1, len(outs))
    ncol = min(4, n)
    nrow = math.ceil(n / ncol)
    panels = 2 if inputs else 1
    fig, axes = plt.subplots(panels * nrow, ncol, figsize=(4.3 * ncol, 3.1 * panels * nrow), squeeze=False)
    for k in range(nrow * ncol):
        r, c = divmod(k, ncol)
        ax_h = axes[panels * r, c]
        ax_s = axes[panels * r + 1, c] if inputs else None
        if k >= len(outs):
            ax_h.set_visible(False)
            if ax_s is not None:
                ax_s.set_visible(False)
            continue
        o = outs[k]
        y = np.asarray(table.column(o.name).to_pylist(), dtype=float)
        y = y[np.isfinite(y) & ~failure]
        label = f"{o.name} [{o.unit}]" if o.unit else o.name
        if y.size:
            ax_h.hist(y, bins=min(40, max(5, int(math.sqrt(y.size)))), color="tab:blue", alpha=0.8)
            ax_h.axvline(o.mean, color="k", lw=1)
            for q in (o.p5, o.p95):
                ax_h.axvline(q, color="k", lw=0.8, ls="--")
        else:
            ax_h.text(0.5, 0.5, "no finite value", ha="center", va="center", transform=ax_h.transAxes)
        ax_h.set_title(label, fontsize=8)
        ax_h.set_ylabel("valves", fontsize=8)
        ax_h.tick_params(labelsize=7)
        ax_h.text(0.02, 0.97, f"n = {o.valves} of {o.valves + o.missing}\nmean {_fmt(o.mean)}\nsd {_fmt(o.sd)}",
                  fontsize=7, va="top", transform=ax_h.transAxes,
                  bbox={"facecolor": "white", "alpha": 0.8, "linewidth": 0})
        if ax_s is not None:
            pos = np.arange(len(inputs))
            ax_s.barh(pos - 0.2, [o.src[i] for i in inputs], height=0.4, color="tab:orange", label="SRC")
            ax_s.barh(pos + 0.2, [o.spearman[i] for i in inputs], height=0.4, color="tab:green",
                      label="Spearman")
            ax_s.set_yticks(pos, inputs, fontsize=7)
            ax_s.axvline(0, color="k", lw=0.6)
            ax_s.set_xlim(-1.05, 1.05)
            ax_s.invert_yaxis()
            ax_s.tick_params(labelsize=7)
            ax_s.set_title(f"sensitivity (linear R^2 = {_fmt(o.r2)})", fontsize=8)
    fig.suptitle(f"{title}: {table.num_rows} valves", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    if inputs:
        handles, labels = axes[1, 0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="upper right", fontsize=7, ncol=2)
    png = io.BytesIO()
    fig.savefig(png, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(Path(path), png.getvalue())
    return Path(path)
