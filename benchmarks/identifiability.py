"""Identifiability of the diagnosis vocabulary on the standard campaign (issue 9, "In the
diagnosis"): which pairs of hypotheses the campaign of sim/campaign.py cannot tell apart,
and which experiment would.

    nice -n 10 python benchmarks/identifiability.py [--quick]

1. Every hypothesis of `vocabulary(PAPER)` (sim/diagnosis/hypotheses.py: the 19 effects'
   fitted knobs, per signal for the sensors, and the five recalibrations) is set to a
   typical value: the magnitude at which the noise-free standard campaign (14 recordings,
   20 kHz) changes by 1.5-2 % NRMSE (the larger of theta and x over the set), found by the
   project's own search (campaign.scale_to_concealment) from the first guesses of the
   rig benchmark (benchmarks/blind/generate_rig.py, VOCABULARY_KINDS m0).
2. Its whitened change: per recording and signal the difference to the nominal campaign,
   band-limited like the diagnosis compares (noise.band_limit: 1 kHz), its offset profiled
   out (the diagnosis profiles one per block), decimated like the diagnosis' fit vectors,
   and scaled by the diagnosis' white noise model at sigma = 0.3 % of full scale
   (noise.white_spectrum: band mean square and degrees of freedom), so that its squared
   norm is the chi-square the diagnosis' acceptance rule (select.acceptance, residuals.chi_square)
   would count for it.
3. Pairwise, A imitated by B: B's knob is fitted to A's change (1-D least squares: first on a
   path of 12-16 values of B around its typical value, then, for every pair whose best
   path point is within 4x of the threshold, by a bounded Brent search between the
   neighbouring path points on the simulated set). The residual chi-square is compared
   with what the acceptance rule needs for one parameter, max(CHI_SQUARE_PER_PARAMETER,
   MODEL_FORM_SHARE * X_floor(A)) (X_floor: the chi-square a misfit of the certified
   model-form size, 0.5 % of every signal's RMS, adds on A's recordings). Below it the
   pair is not separable by the standard campaign: the data cannot show that B misses
   anything. Both directions are measured.
4. Each non-separable pair: discriminate.discriminate on (A at its typical value, B at its
   fitted value) names the candidate experiment with the largest predicted difference over
   what the rig resolves (>= 2: it separates them).

All on the whole campaign (the diagnosis judges on its selection third: the chi-squares
and X_floor both scale with the recordings, CHI_SQUARE_PER_PARAMETER does not). The
high-band power blocks of the diagnosis (above 1 kHz) are not included. Writes
benchmarks/results/identifiability.md (or identifiability_quick.md) and prints it.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import minimize_scalar

sys.path.insert(0, str(Path(__file__).resolve().parent))
from report import write_result  # noqa: E402  benchmarks/report.py

from valve2d.sim.campaign import (  # noqa: E402
    DEFAULT_NOISE_FRAC,
    DEFAULT_SAMPLE_RATE_HZ,
    SIGNALS,
    campaign_plan,
    full_scale,
    resample,
    scale_to_concealment,
    set_nrmse,
    simulate_campaign,
)
from valve2d.sim.diagnosis.discriminate import SEPARATES, discriminate  # noqa: E402
from valve2d.sim.diagnosis.hypotheses import vocabulary  # noqa: E402
from valve2d.sim.diagnosis.noise import MODEL_FORM_FLOOR, band_limit, white_spectrum  # noqa: E402
from valve2d.sim.diagnosis.replay import Spec  # noqa: E402
from valve2d.sim.diagnosis.select import CHI_SQUARE_PER_PARAMETER, MODEL_FORM_SHARE  # noqa: E402
from valve2d.sim.errors import NumericalInstability, Valve2dError  # noqa: E402
from valve2d.sim.parameters import PAPER  # noqa: E402

P = PAPER
TARGET = (0.015, 0.02)          # NRMSE change of a typical value
REFINE_WITHIN = 4.0             # Brent-refit pairs whose path chi-square is below 4x the threshold
IN_BAND_SHARE = 0.1             # a typical value whose in-band chi-square is below a tenth of a
                                # 1.75 % in-band change is searched again in-band (in_band_value)


# ------------------------------------------------------------------ magnitudes
@dataclass(frozen=True)
class Magnitude:
    """A hypothesis' knob as a magnitude m (m = 0: no change where the knob has such a
    point): value(m), the first guess m0, the physical range of m, and whether m is signed
    (a nominal value that can be wrong either way)."""

    value: object
    m0: float
    m_range: tuple
    signed: bool = False
    note: str = ""


def magnitudes(p=P) -> dict[str, Magnitude]:
    """m0 and ranges after benchmarks/blind/generate_rig.py VOCABULARY_KINDS (the rig
    benchmark's first guesses), mapped on the diagnosis' own knobs."""
    out = {
        "rotary_friction": Magnitude(lambda m: m, 4e-3, (1e-6, 0.36)),
        "load_torque": Magnitude(lambda m: m, 3e-3, (-0.36, 0.36), signed=True),
        "detent_torque": Magnitude(lambda m: m, 8e-3, (1e-6, 0.045), note="T_d < T_m/4"),
        "coil_lag": Magnitude(lambda m: m, 3e-5, (1e-8, 1e-3)),
        "coupling_compliance": Magnitude(lambda m: p.k_t / (1.0 + m), 4.0, (0.01, 200.0), note="k_t = k_t0/(1+m)"),
        "clearance_leakage": Magnitude(lambda m: m, 5e-14, (1e-17, 1e-11)),
        "supply_pressure": Magnitude(lambda m: p.p_s * math.exp(-m), 0.05, (-1.0, 1.0), signed=True,
                                     note="p_s = p_s0 exp(-m)"),
        "oil_compressibility": Magnitude(lambda m: p.bulk_modulus * math.exp(-m), 1.5, (math.log(3.0), 1.9),
                                         note="bulk = 1.4 GPa exp(-m); the knob stops at a third of nominal"),
        "spool_friction": Magnitude(lambda m: m, 80.0, (0.012, 1000.0)),
        "flow_force": Magnitude(lambda m: m, 0.6, (0.01, 10.0), note="k_f (phi_j 69 deg)"),
        "laminar_transition": Magnitude(lambda m: m, 300.0, (0.1, 1e4), note="Re_c"),
        "clearance_geometry": Magnitude(lambda m: 1.0 / m, 1000.0, (1.0 / 0.06, 1.0 / 6e-5), note="l_land = 1/m"),
        "voltage_drive": Magnitude(lambda m: m, 0.02, (1e-4, 1.0),
                                   note="K_b, at the hypothesis' R_ph 1 ohm, K_e 0, L_ph T/20 (L_ph not fitted here)"),
        "breakaway_friction": Magnitude(lambda m: m, 4e-3, (1e-6, 0.36), note="T_s, T_f = T_s/2"),
        "coupling_backlash": Magnitude(lambda m: m, 1.5e-3, (1e-6, 0.02)),
        "cavitation": Magnitude(lambda m: -1e5 + m, 1e6, (0.0, 0.45 * p.p_s + 1e5), note="p_v = -1 bar + m"),
    }
    for sig in SIGNALS:
        out[f"sensor_delay[{sig}]"] = Magnitude(lambda m: m, 2e-5, (1e-8, 1e-3))
        out[f"sensor_gain[{sig}]"] = Magnitude(lambda m: math.exp(m), 0.015, (-0.3, 0.3), signed=True,
                                               note="k = exp(m)")
        out[f"sensor_lowpass[{sig}]"] = Magnitude(lambda m: 1.0 / m, 1 / 3000.0, (5e-6, 1 / 200.0),
                                                  note="f = 1/m")
    for name in ("J_g", "T_m", "B_r", "h0", "C_d"):
        nominal = getattr(p, name)
        out[f"recalibration:{name}"] = Magnitude((lambda v: lambda m: v * math.exp(m))(nominal), 0.05, (-1.0, 1.0),
                                                 signed=True, note=f"{name} = nominal exp(m)")
    return out


def clip_to_knob(h, mag: Magnitude, m: float) -> bool:
    """Whether value(m) lies inside the hypothesis' fitted range."""
    v = mag.value(m)
    return h.knob.lo <= v <= h.knob.hi


def truth_of(h, value: float, p=P) -> tuple[tuple, dict | None]:
    """(effects, recalibration) of hypothesis h at `value`, through the hypothesis' own apply."""
    spec = h.apply(Spec(p), value)
    recal = {h.name: value} if h.kind == "recalibration" else None
    return tuple(spec.effects) + tuple(spec.sensor), recal


# ------------------------------------------------------------------ the whitened campaign
@dataclass
class Campaign:
    """A plan, its nominal noise-free signals and the diagnosis' noise model per block."""

    plan: list
    params: object = P
    sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ
    noise_frac: float = DEFAULT_NOISE_FRAC
    nominal: list = field(default_factory=list)
    band: object = None
    scale: dict = field(default_factory=dict)      # (recording, signal) -> sqrt(dof / (n_dec noise_ms))
    simulations: int = 0
    failures: int = 0
    _cache: dict = field(default_factory=dict)

    def __post_init__(self):
        self.band = band_limit(self.sample_rate_hz, self.params.T)
        self.sigma = {s: self.noise_frac * full_scale(self.params)[s] for s in SIGNALS}
        self.nominal = self.signals((), None)
        for i, cols in enumerate(self.nominal):
            duration = float(cols["t"][-1] - cols["t"][0])
            n_dec = len(cols["t"][:: self.band.decimation])
            for s in SIGNALS:
                spec = white_spectrum(self.sigma[s], self.sample_rate_hz)
                noise_ms = spec.band_ms(self.band)
                dof = spec.dof_of_ms(duration, self.band)
                self.scale[i, s] = (math.sqrt(dof / (n_dec * noise_ms)), dof, noise_ms)

    def signals(self, effects, recal) -> list[dict] | None:
        """Noise-free sampled columns of every recording (None: the run blew up)."""
        self.simulations += 1
        try:
            res = simulate_campaign(self.params, effects, recal, self.plan)
        except (NumericalInstability, Valve2dError):
            self.failures += 1
            return None
        return [resample(r, rec.sample_rate_hz or self.sample_rate_hz) for r, rec in zip(res, self.plan)]

    def _blocks(self, cols: list[dict], ref: list[dict] | None):
        for i, c in enumerate(cols):
            for s in SIGNALS:
                y = c[s] - ref[i][s] if ref is not None else c[s]
                d = self.band.apply(y)
                d = d - d.mean()                       # the offset the diagnosis profiles out
                yield i, s, d

    def whiten(self, cols: list[dict]) -> np.ndarray:
        """The whitened change of `cols` against the nominal campaign: its squared norm is
        the chi-square sum_b dof_b ms_b / noise_ms_b of residuals.chi_square."""
        parts = [d[:: self.band.decimation] * self.scale[i, s][0] for i, s, d in self._blocks(cols, self.nominal)]
        return np.concatenate(parts)

    def floor_chi_square(self, cols: list[dict]) -> float:
        """X_floor of residuals.chi_square: what a model-form misfit of MODEL_FORM_FLOOR of every
        signal's (band-limited, offset-free) RMS adds on these recordings."""
        return float(sum(self.scale[i, s][1] * MODEL_FORM_FLOOR**2 * float(np.mean(d**2)) / self.scale[i, s][2]
                         for i, s, d in self._blocks(cols, None)))

    def change(self, h, mag: Magnitude, m: float, keep: bool = False):
        """(whitened change, signals or None) of hypothesis h at magnitude m; the whitened
        change is cached, the signals only computed again when `keep` asks for them."""
        key = (h.key, round(m, 14))
        if key in self._cache and not keep:
            return self._cache[key], None
        cols = self.signals(*truth_of(h, mag.value(m), self.params))
        self._cache[key] = None if cols is None else self.whiten(cols)
        return self._cache[key], cols


def need_for(campaign: Campaign, cols: list[dict]) -> float:
    """What select.acceptance needs for one parameter on these recordings."""
    return max(CHI_SQUARE_PER_PARAMETER, MODEL_FORM_SHARE * campaign.floor_chi_square(cols))


# ------------------------------------------------------------------ typical values
def typical_value(campaign: Campaign, h, mag: Magnitude) -> tuple[float, float, str]:
    """(m, NRMSE change, how found) of hypothesis h on the standard campaign: the campaign's own
    magnitude search to 1.5-2 % NRMSE (scale_to_concealment: a secant in log-log, bracketing,
    positive m); when no value in the range reaches it, the largest of the range."""
    lo, hi = TARGET
    found = scale_to_concealment(lambda m: truth_of(h, mag.value(m), campaign.params), 0.5 * (lo + hi), mag.m0,
                                 campaign.nominal, campaign.params, m_max=mag.m_range[1],
                                 rel_tol=(hi - lo) / (hi + lo), accept=(0.5 * lo, 1.5 * hi))
    if found is not None:
        m, nrmse = found
        return m, max(nrmse.values()), "search"
    for m, how in ((mag.m_range[1], "largest of the range (1.5 % not reached)"), (mag.m0, "first guess")):
        cols = campaign.change(h, mag, m, keep=True)[1]
        if cols is not None:
            return m, max(set_nrmse(cols, campaign.nominal).values()), how
    return mag.m0, math.nan, "could not be simulated"


def in_band_target(campaign: Campaign, cols: list[dict]) -> float:
    """The chi-square of a change whose band-limited, offset-free RMS is the middle of TARGET
    on every signal: (1.75 % / MODEL_FORM_FLOOR)^2 X_floor."""
    return (0.5 * sum(TARGET) / MODEL_FORM_FLOOR) ** 2 * campaign.floor_chi_square(cols)


def in_band_value(campaign: Campaign, h, mag: Magnitude, m: float, target: float) -> tuple[float, str]:
    """A change of 1.5-2 % NRMSE that the comparison hardly sees (an offset it profiles out, a
    ringing above the band): the magnitude whose whitened chi-square is `target` instead
    (a secant in log-log, at most 10 tries, inside the range), else the largest of the range."""
    hist, best = [], None
    for _ in range(10):
        w = campaign.change(h, mag, m)[0]
        x = float(np.sum(w**2)) if w is not None else math.nan
        if math.isfinite(x) and x > 0:
            miss = abs(math.log(x / target))
            if best is None or miss < best[0]:
                best = (miss, m)
            if miss < math.log(1.3):
                return m, "in-band search"
            hist.append((math.log(m), math.log(x)))
        if not hist:
            break
        slope = 2.0
        if len(hist) >= 2 and hist[-1][0] != hist[-2][0]:
            slope = min(max((hist[-1][1] - hist[-2][1]) / (hist[-1][0] - hist[-2][0]), 0.3), 6.0)
        step = max(min((math.log(target) - hist[-1][1]) / slope, 2.5), -2.5)
        new = min(max(math.exp(hist[-1][0] + step), mag.m_range[0]), mag.m_range[1])
        if new == m:
            break
        m = new
    if best is None:
        return m, "in-band search failed"
    return best[1], "in-band search (not reached in the range: the closest tried)"


# ------------------------------------------------------------------ refits
def path_of(h, mag: Magnitude, m_typ: float, quick: bool = False) -> list[float]:
    """The values of B's magnitude the first screen tries: both signs for a signed knob."""
    if mag.signed:
        f = (0.1, 0.3, 0.7, 1.0, 1.5, 3.0) if quick else (0.1, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0)
        ms = sorted([-k * abs(m_typ) for k in f] + [k * abs(m_typ) for k in f])
    else:
        ms = [m_typ * k for k in np.geomspace(1 / 30.0, 4.0, 8 if quick else 12)]
    return [m for m in ms if mag.m_range[0] <= m <= mag.m_range[1] and clip_to_knob(h, mag, m)]


def _coord(mag, m):
    return m if mag.signed else math.log(m)


def _uncoord(mag, s):
    return s if mag.signed else math.exp(s)


@dataclass
class Refit:
    a: str
    b: str
    m: float               # B's fitted magnitude
    value: float           # B's fitted knob value
    chi_square: float      # residual chi-square
    share: float           # residual RMS / A's change RMS (whitened)
    need: float            # what acceptance needs for one parameter
    refined: bool
    at_edge: bool

    @property
    def separable(self) -> bool:
        return self.chi_square >= self.need


def refit(campaign: Campaign, target: np.ndarray, need: float, hb, mag: Magnitude, path: list[float],
          a_key: str, refine: bool = True, maxiter: int = 14) -> Refit | None:
    """B's knob fitted to A's whitened change `target`: the best path point, then Brent."""
    pts = []
    for m in path:
        w = campaign.change(hb, mag, m)[0]
        if w is not None:
            pts.append((m, float(np.sum((target - w) ** 2))))
    if not pts:
        return None
    k = min(range(len(pts)), key=lambda j: pts[j][1])
    m_best, x_best = pts[k]
    refined = False
    if refine and x_best < REFINE_WITHIN * need and len(pts) > 1:
        lo = _coord(mag, pts[max(k - 1, 0)][0])
        hi = _coord(mag, pts[min(k + 1, len(pts) - 1)][0])

        def cost(s):
            w = campaign.change(hb, mag, _uncoord(mag, s))[0]
            return float(np.sum((target - w) ** 2)) if w is not None else math.inf

        r = minimize_scalar(cost, bounds=(lo, hi), method="bounded", options={"xatol": 1e-3 * (hi - lo) + 1e-9,
                                                                              "maxiter": maxiter})
        if r.fun < x_best:
            m_best, x_best = _uncoord(mag, float(r.x)), float(r.fun)
        refined = True
    norm = float(np.sum(target**2))
    return Refit(a_key, hb.key, m_best, mag.value(m_best), x_best, math.sqrt(x_best / norm) if norm > 0 else math.nan,
                 need, refined, k in (0, len(pts) - 1))


# ------------------------------------------------------------------ the run
def measure(quick: bool = False, plan=None, only: tuple | None = None, discriminate_pairs: bool = True,
            typical: dict | None = None, in_band: bool = True, log=print) -> dict:
    """Everything the report needs. `plan` (default: the standard campaign), `only` (hypothesis
    keys), `typical` ({key: m} for every hypothesis: no search; needed for another plan) serve
    the test."""
    if plan is not None and typical is None:
        raise ValueError("the typical-value search runs on the standard campaign: another plan needs `typical`")
    cpu0 = time.process_time()
    campaign = Campaign(list(plan) if plan is not None else campaign_plan(P))
    hyps = vocabulary(P, only=only)
    mags = magnitudes(P)
    rows = {}
    for h in hyps:
        mag = mags[h.key]
        if typical is not None:
            m, how = typical[h.key], "given"
        else:
            m, _, how = typical_value(campaign, h, mag)
        first = None
        if how == "search" and in_band:
            w, cols = campaign.change(h, mag, m, keep=True)
            if w is not None and float(np.sum(w**2)) < IN_BAND_SHARE * in_band_target(campaign, cols):
                first = (mag.value(m), max(set_nrmse(cols, campaign.nominal).values()), float(np.sum(w**2)))
                m, how = in_band_value(campaign, h, mag, m, in_band_target(campaign, cols))
        w, cols = campaign.change(h, mag, m, keep=True)
        if w is None:
            log(f"{h.key}: the typical value {mag.value(m):.4g} could not be simulated")
            continue
        nrmse = max(set_nrmse(cols, campaign.nominal).values())
        rows[h.key] = {"h": h, "mag": mag, "m": m, "value": mag.value(m), "nrmse": nrmse, "how": how, "w": w,
                       "first": first,
                       "chi_square": float(np.sum(w**2)), "need": need_for(campaign, cols),
                       "path": path_of(h, mag, m, quick)}
        log(f"{h.key}: {h.knob.name} = {mag.value(m):.4g} {h.knob.unit} ({how}), NRMSE {100 * nrmse:.2f} %, "
            f"chi-square {rows[h.key]['chi_square']:.3g}  [cpu {time.process_time() - cpu0:.0f} s]")
    fits = {}
    for ka, ra in rows.items():
        for kb, rb in rows.items():
            if ka == kb:
                continue
            f = refit(campaign, ra["w"], ra["need"], rb["h"], rb["mag"], rb["path"], ka, maxiter=6 if quick else 14)
            if f is not None:
                fits[ka, kb] = f
        log(f"refits of {ka}: done [cpu {time.process_time() - cpu0:.0f} s]")
    verdicts = {}
    if discriminate_pairs:
        noise = {s: campaign.sigma[s] for s in SIGNALS}
        for (ka, kb), f in fits.items():
            if f.separable or rows[ka]["chi_square"] < rows[ka]["need"]:   # not detectable at all: no pair to split
                continue
            ea, ra_ = truth_of(rows[ka]["h"], rows[ka]["value"])
            eb, rb_ = truth_of(rows[kb]["h"], f.value)
            spec_a, spec_b = _spec(ea, ra_), _spec(eb, rb_)
            try:
                verdicts[ka, kb] = discriminate(spec_a, spec_b, noise_sigma=noise,
                                                sample_rate_hz=campaign.sample_rate_hz, quick=quick)
            except (NumericalInstability, Valve2dError) as exc:
                verdicts[ka, kb] = {"best": None, "separable": False, "error": str(exc)}
        log(f"discrimination: {len(verdicts)} pairs [cpu {time.process_time() - cpu0:.0f} s]")
    return {"rows": rows, "fits": fits, "verdicts": verdicts, "cpu_s": time.process_time() - cpu0,
            "simulations": campaign.simulations, "failures": campaign.failures, "quick": quick}


def _spec(effects, recal) -> Spec:
    from valve2d.sim.diagnosis.replay import split_effects

    params = P.replace(**recal) if recal else P
    physics, sensor = split_effects(effects)
    return Spec(params, physics, sensor)


# ------------------------------------------------------------------ the report
def _short(key: str) -> str:
    return key.replace("recalibration:", "recal ").replace("sensor_", "s_")


def render(out: dict) -> str:
    rows, fits, verdicts = out["rows"], out["fits"], out["verdicts"]
    keys = list(rows)
    lines = ["# Identifiability of the diagnosis vocabulary on the standard campaign", ""]
    if out["quick"]:
        lines += ["**--quick run**: shorter refit paths (8-12 values), at most 6 Brent steps, the quick plan of "
                  "discriminate.py.", ""]
    lines += [
        "`python benchmarks/identifiability.py` (docstring: method). The standard campaign of sim/campaign.py "
        "(14 recordings, 20 kHz), noise-free; noise model: white, sigma = 0.3 % of full scale per sample, "
        "band-limited at 1 kHz like the diagnosis (noise.band_limit), offset profiled out. A pair (A, B) is "
        f"**not separable** when B's knob fitted to A's change leaves a chi-square below what the acceptance rule "
        f"needs for one parameter, max({CHI_SQUARE_PER_PARAMETER:g}, {MODEL_FORM_SHARE:g} X_floor(A)) "
        f"(select.acceptance; X_floor: a {100 * MODEL_FORM_FLOOR:g} % model-form misfit on every signal). "
        f"Share: residual RMS over A's change RMS (whitened). The separating experiment: discriminate.py's plan, "
        f"ratio = predicted difference over what the rig resolves (>= {SEPARATES:g} separates). Every pair below "
        f"was refitted by Brent's method on the simulated set after the path screen.", "",
        f"CPU time of the run: {out['cpu_s']:.0f} s (time.process_time, {out['simulations']} campaign simulations, "
        f"{out['failures']} failed).", "",
        "## Not separable by the standard campaign (A imitated by B)", "",
        "| A (truth) | B (fitted) | B's value | residual share | chi-square | needs | separating experiment | ratio |",
        "|---|---|---|---|---|---|---|---|",
    ]
    seen = {k for k, r in rows.items() if r["chi_square"] >= r["need"]}
    bad = sorted(((k, f) for k, f in fits.items() if not f.separable and k[0] in seen),
                 key=lambda kf: kf[1].chi_square / kf[1].need)
    for (ka, kb), f in bad:
        v = verdicts.get((ka, kb), {})
        best = v.get("best")
        exp = (best["experiment"] + f" ({best['signal']})") if best else v.get("error", "none simulated")
        if best and not v.get("separable"):
            exp = "none in the plan; best: " + exp
        ratio = f"{best['difference_over_resolution']:.3g}" if best else "-"
        unit = rows[kb]["h"].knob.unit
        lines.append(f"| {ka} | {kb} | {f.value:.4g} {unit}{' (edge)' if f.at_edge else ''} | {100 * f.share:.1f} % | "
                     f"{f.chi_square:.3g} | {f.need:.3g} | {exp} | {ratio} |")
    if not bad:
        lines.append("| (none) | | | | | | | |")
    unseen = [k for k in rows if k not in seen]
    if unseen:
        lines += ["", "Not detectable at all at the value used (the change's own chi-square is below what the rule "
                  "needs: every model, the nominal one included, explains it equally well): "
                  + ", ".join(f"{k} (chi-square {rows[k]['chi_square']:.3g})" for k in unseen) + "."]
    lines += ["", "## Typical values", "",
              "1.5-2 % NRMSE change of the campaign (scale_to_concealment from the first guesses of "
              "benchmarks/blind/generate_rig.py). Where the comparison sees less than a tenth of that (a change "
              "that is mostly an offset, which the diagnosis profiles out, or above its 1 kHz band) the value is "
              "searched again for an in-band, offset-free change of 1.75 % (`in-band search`); the first value "
              "is given too. Chi-square: of the change itself; need: max(25, 0.5 X_floor).", "",
              "| hypothesis | knob | value | NRMSE change | chi-square | need | how | at 1.5-2 % NRMSE |",
              "|---|---|---|---|---|---|---|---|"]
    for k, r in rows.items():
        h = r["h"]
        first = r.get("first")
        was = f"{first[0]:.4g} {h.knob.unit}: {100 * first[1]:.2f} %, chi-square {first[2]:.3g}" if first else ""
        lines.append(f"| {k} | {h.knob.name} | {r['value']:.4g} {h.knob.unit} | {100 * r['nrmse']:.2f} % | "
                     f"{r['chi_square']:.3g} | {r['need']:.3g} | {r['how']} | {was} |")
    lines += ["", "## Every pair: residual share [%] of A's change left by the best B (rows A, columns B; "
              "`*` not separable; `n`: A not detectable at all; above 100: every value of B's path makes the fit "
              "worse than none, its smallest being 1/30 of its typical value)", ""]
    idx = {k: i for i, k in enumerate(keys)}
    lines += ["| A \\ B | " + " | ".join(str(idx[k]) for k in keys) + " |", "|---" * (len(keys) + 1) + "|"]
    for ka in keys:
        cells = []
        for kb in keys:
            f = fits.get((ka, kb))
            mark = "" if f is None or f.separable else ("*" if ka in seen else "n")
            if ka == kb or f is None:
                cells.append("" if ka == kb else "-")
            else:
                cells.append("no change" if math.isnan(f.share) else f"{100 * f.share:.0f}{mark}")
        lines.append(f"| {idx[ka]} {_short(ka)} | " + " | ".join(cells) + " |")
    lines += ["", "## Nearest imitator of each hypothesis", "",
              "| A | nearest B | residual share | chi-square / need |", "|---|---|---|---|"]
    for ka in [k for k in keys if k in seen]:
        cand = [(f.chi_square / f.need, kb, f) for (a, kb), f in fits.items() if a == ka]
        if cand:
            q, kb, f = min(cand, key=lambda c: c[0])
            lines.append(f"| {ka} | {kb} | {100 * f.share:.1f} % | {q:.3g} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="shorter refit paths, the quick discriminating plan; writes identifiability_quick.md")
    args = ap.parse_args(argv)
    out = measure(quick=args.quick)
    write_result("identifiability_quick" if args.quick else "identifiability", render(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
