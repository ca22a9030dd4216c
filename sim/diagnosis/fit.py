"""Fitting hypotheses: bounded nonlinear least squares on batched rollouts.

The residual is residuals.Evaluation.vector (band-limited, aligned, weighted
by noise plus model-form floor) over the fit split; parameters are fitted in
z = log(value) (or value/scale for signed and delay knobs) with
scipy.optimize.least_squares (trust-region reflective, bounds). The
finite-difference Jacobian is computed here: all perturbed models of one
iteration go to MuJoCo in one batch, which keeps both cores busy, and the
time-shift nuisance is re-optimised inside every evaluation.

Why not mujoco.sysid: it is the natural tool (its `calculate_intervals` is the
Jacobian covariance used below, and it supports custom rollouts), but in this
environment it does not import (its optional dependencies `absl`/`colorama` are
absent and the project may not add dependencies), and its parameters are
written into an MjSpec, whereas valve2d's parameters reach the plugin through
`model.build_model` and the controller schedule; a custom rollout would have
left little of it in use.

Intervals (95 %): the sandwich covariance of the least-squares estimate,

    Cov(z) = (J^T J)^-1 [sum_b tau_b v_b J_b^T J_b] (J^T J)^-1,

with, per comparison block b, v_b the residual variance per sample at the
optimum (noise plus whatever misfit remains, so a poor fit widens the
interval) and tau_b its integrated autocorrelation time (band-limited and
systematic residuals are not independent sample to sample). A rolled-out
model is also not exactly smooth in its parameters (stick-slip, PWM edges
against integration steps): a 7-point profile of the cost along each
parameter measures that roughness, moves the estimate to the smooth
optimum and widens the interval by it (_profile_jitter); both parts are
reported. A third part is the model-form allowance: the change of the
parameter whose effect on the fitted recordings stays within the simulator's
certified accuracy (noise.MODEL_FORM_FLOOR) cannot be resolved whatever the
noise (_model_form_halfwidth); it is added in quadrature, so an interval never
claims more precision than the model has. A parameter whose interval spans
more than a factor e (log knobs) or that sits on its bound is flagged as not
identifiable; so is one correlated |rho| > 0.98 with another.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from .residuals import Evaluation, evaluate_many

__all__ = ["CONSISTENCY_P", "Consistency", "Context", "FitResult", "build_spec", "cochran_q", "consistency",
           "evaluate_values", "fd_points", "fit", "step_error"]

_BAD_RESIDUAL = 1e3
_PROFILE_ROUNDS = 5


@dataclass
class Context:
    """What every fit needs: the replayer, the comparison targets, budgets."""

    replayer: object
    targets: list
    progress: object = None


@dataclass
class FitResult:
    hypotheses: tuple            # Hypothesis objects, in order
    values: tuple                # fitted value per hypothesis (natural units)
    spec: object                 # the fitted model
    evaluation: Evaluation       # on the fit split, at the fit's timestep
    dt: float
    interval95: tuple = ()       # (lo, hi) per value: statistical + numerical roughness
    interval95_statistical: tuple = ()
    profile_jitter_z: tuple = ()
    spec_base: object = None     # the model the hypotheses are applied to
    identifiable: tuple = ()
    notes: list = field(default_factory=list)
    nfev: int = 0
    converged: bool = True

    @property
    def score(self) -> float:
        return self.evaluation.score

    def params(self) -> dict:
        return {h.knob.name: v for h, v in zip(self.hypotheses, self.values)}


def build_spec(base, hyps, values):
    spec = base
    for h, v in zip(hyps, values):
        spec = h.apply(spec, v)
    return spec


def evaluate_values(ctx: Context, base, hyps, values_list, *, indices, dt, full: bool = False) -> list[Evaluation]:
    """Evaluations of several value sets of the same hypotheses (one batch); `full` also
    computes the physical residuals (residuals.evaluate)."""
    from ..errors import Valve2dError
    from .residuals import Evaluation

    specs = []
    for vals in values_list:
        try:
            specs.append(build_spec(base, hyps, vals))
        except Valve2dError:            # a value the effect refuses: this model does not exist
            specs.append(None)
    valid = [s for s in specs if s is not None]
    evs = iter(evaluate_many(ctx.targets, ctx.replayer.predict(valid, indices, dt), indices, full=full)
               if valid else ())
    return [next(evs) if s is not None else Evaluation(0.0, {}, failed=True) for s in specs]


def _autocorr_time(r: np.ndarray, max_lag: int = 50) -> float:
    r = r - np.mean(r)
    var = float(np.dot(r, r))
    if var <= 0 or len(r) < 8:
        return 1.0
    tau = 1.0
    for k in range(1, min(max_lag, len(r) // 4)):
        rho = float(np.dot(r[:-k], r[k:])) / var
        if rho < 0.05:
            break
        tau += 2.0 * rho
    return tau


def fit(ctx: Context, base, hyps, starts, *, indices, dt, max_nfev: int = 12,
        model_form: dict | None = None, intervals: bool = True) -> FitResult:
    """Least-squares fit of the knobs of `hyps` (jointly) from each start; best kept.

    `model_form` {(recording, signal): relative error} raises the model-form floor of
    the intervals where the replay's own error is measured to be larger;
    `intervals=False` skips them (a candidate being judged needs only its values)."""
    indices = list(indices)
    knobs = [h.knob for h in hyps]
    lo = np.array([k.z_bounds[0] for k in knobs])
    hi = np.array([k.z_bounds[1] for k in knobs])
    width = None
    best = None
    total_nfev = 0
    for start in starts:
        z0 = np.clip(np.array([k.to_z(v) for k, v in zip(knobs, start)]), lo + 1e-9, hi - 1e-9)
        memo = {}

        def values_of(z):
            return tuple(k.from_z(float(zi)) for k, zi in zip(knobs, z))

        def evaluate_z(zs, memo=memo):
            todo = [tuple(z) for z in zs if tuple(z) not in memo]
            if todo:
                evs = evaluate_values(ctx, base, hyps, [values_of(z) for z in todo], indices=indices, dt=dt)
                for z, ev in zip(todo, evs):
                    memo[z] = ev
            return [memo[tuple(z)] for z in zs]

        def vector(ev):
            nonlocal width
            if ev.failed:
                return np.full(width, _BAD_RESIDUAL)
            v = ev.vector(ctx.targets)
            width = len(v)
            return v

        first = evaluate_z([z0])[0]
        if first.failed:
            continue
        vector(first)

        def fun(z):
            return vector(evaluate_z([z])[0])

        def jac(z):
            steps = fd_points(knobs, z, hi)
            evs = evaluate_z([z] + [zz for zz, _ in steps])
            f0 = vector(evs[0])
            return np.column_stack([(vector(ev) - f0) / h for ev, (_, h) in zip(evs[1:], steps)])

        sol = least_squares(fun, z0, jac=jac, bounds=(lo, hi), method="trf", x_scale=1.0,
                            max_nfev=max_nfev, xtol=1e-5, ftol=1e-6, gtol=1e-8)
        total_nfev += sol.nfev
        if len(knobs) == 1:
            sol = _scalar_polish(evaluate_z, sol, knobs[0], lo[0], hi[0])
        ev = evaluate_z([sol.x])[0]
        if best is None or ev.score < best[1].score:
            best = (sol, ev, values_of(sol.x))
    if best is None:
        raise FloatingPointError("every start of the fit failed to simulate")
    sol, ev, values = best
    result = FitResult(tuple(hyps), values, build_spec(base, hyps, values), ev, dt, nfev=total_nfev,
                       converged=bool(sol.status > 0), spec_base=base)
    if intervals:
        _intervals(ctx, result, sol, knobs, lo, hi, indices, dt, jac, model_form or {})
    return result


def fd_points(knobs, z, hi) -> list:
    """The forward finite-difference points of a Jacobian at z: per knob j, (z + h_j e_j, h_j)
    with h_j its fd_step, taken backwards where the forward point would pass the upper bound."""
    out = []
    for j, k in enumerate(knobs):
        h = k.fd_step(z[j])
        if z[j] + h > hi[j]:
            h = -h
        zz = z.copy()
        zz[j] += h
        out.append((zz, h))
    return out


def _scalar_polish(evaluate_z, sol, knob, lo, hi):
    """A one-knob fit checked on a bracket around the least-squares solution: the cost of
    a rolled-out model is rough in its parameters (stick-slip, PWM edges), and a
    trust-region step from a finite-difference slope can stop short on a flat, rough
    valley. Six points at +-(0.07, 0.15, 0.3) in z (log knobs; linear knobs in units of
    their finite-difference step) go in one batch, then the vertex of the parabola
    through the best and its neighbours; the lowest score wins."""
    from types import SimpleNamespace

    z0 = float(sol.x[0])
    unit = 1.0 if knob.log else 10.0 * knob.fd_step(z0)
    zs = sorted({float(np.clip(z0 + s * unit, lo, hi)) for s in (-0.3, -0.15, -0.07, 0.07, 0.15, 0.3)} | {z0})
    evs = evaluate_z([np.array([z]) for z in zs])
    pts = [(z, ev.score) for z, ev in zip(zs, evs) if not ev.failed and math.isfinite(ev.score)]
    if len(pts) < 3:
        return sol
    k = min(range(len(pts)), key=lambda j: pts[j][1])
    best_z, best_s = pts[k]
    if 0 < k < len(pts) - 1:
        (a, fa), (b, fb), (c, fc) = pts[k - 1], pts[k], pts[k + 1]
        den = (a - b) * (a - c) * (b - c)
        A = (c * (fb - fa) + b * (fa - fc) + a * (fc - fb)) / den
        B = (c * c * (fa - fb) + b * b * (fc - fa) + a * a * (fb - fc)) / den
        if A > 0:
            zv = float(np.clip(-B / (2 * A), a, c))
            ev = evaluate_z([np.array([zv])])[0]
            if not ev.failed and ev.score < best_s:
                best_z, best_s = zv, ev.score
    if best_z == z0:
        return sol
    return SimpleNamespace(x=np.array([best_z]), status=sol.status, nfev=sol.nfev)


def _intervals(ctx, result: FitResult, sol, knobs, lo, hi, indices, dt, jac, model_form) -> None:
    z = sol.x
    J = jac(z)
    ev = result.evaluation
    r = ev.vector(ctx.targets)
    n_par = len(knobs)
    JtJ = J.T @ J
    meat = _sandwich_meat(r, J, [sl for _, sl in ev.block_slices(ctx.targets)])
    try:
        bread = np.linalg.pinv(JtJ, rcond=1e-12)
    except np.linalg.LinAlgError:
        bread = np.full_like(JtJ, np.inf)
    cov = bread @ meat @ bread
    sens = np.sqrt(np.maximum(np.diag(JtJ), 0.0))
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    jitter, offset = _profile_jitter(ctx, result, knobs, z, sd, lo, hi, indices, dt, float(r @ r))
    model_form = _model_form_halfwidth(ctx, ev, J, model_form)
    if np.any(offset != 0):
        z_s = np.clip(z + offset, lo, hi)
        values = tuple(k.from_z(float(v)) for k, v in zip(knobs, z_s))
        ev_s = evaluate_values(ctx, result.spec_base, list(result.hypotheses), [list(values)], indices=indices,
                               dt=dt)[0]
        if not ev_s.failed:
            result.values, result.evaluation = values, ev_s
            result.spec = build_spec(result.spec_base, result.hypotheses, values)
            z = z_s
    intervals, ident, stat = [], [], []
    for j, k in enumerate(knobs):
        half_stat = 1.96 * sd[j] if sens[j] > 1e-12 else math.inf
        half = math.hypot(half_stat, jitter[j], model_form[j]) if math.isfinite(half_stat) else math.inf
        stat.append((k.from_z(z[j] - half_stat), k.from_z(z[j] + half_stat)) if math.isfinite(half_stat)
                    else (math.nan, math.nan))
        zlo, zhi = z[j] - half, z[j] + half
        intervals.append((k.from_z(max(zlo, -700.0)) if math.isfinite(zlo) else (0.0 if k.log else -math.inf),
                          k.from_z(min(zhi, 700.0)) if math.isfinite(zhi) else math.inf))
        ok = True
        span = (hi[j] - lo[j])
        if not math.isfinite(half) or (k.log and half > 1.0) or (not k.log and half > 0.25 * span):
            ok = False
            result.notes.append(f"{k.name}: not identifiable from these recordings "
                                f"(95 % interval {_fmt(intervals[-1][0])} .. {_fmt(intervals[-1][1])} {k.unit})")
        if min(z[j] - lo[j], hi[j] - z[j]) < 1e-3 * span:
            ok = False
            result.notes.append(f"{k.name}: the fit ends on its bound {_fmt(k.from_z(z[j]))} {k.unit}")
        ident.append(ok)
    if n_par > 1 and np.all(np.isfinite(cov)):
        d = np.sqrt(np.maximum(np.diag(cov), 1e-300))
        corr = cov / np.outer(d, d)
        for a in range(n_par):
            for b in range(a + 1, n_par):
                if abs(corr[a, b]) > 0.98:
                    ident[a] = ident[b] = False
                    result.notes.append(f"{knobs[a].name} and {knobs[b].name} are correlated "
                                        f"(rho = {corr[a, b]:+.3f}): only a combination is identified")
    result.interval95 = tuple(intervals)
    result.interval95_statistical = tuple(stat)
    result.profile_jitter_z = tuple(float(v) for v in jitter)
    result.identifiable = tuple(ident)


def _model_form_halfwidth(ctx, ev, J, measured: dict) -> np.ndarray:
    """Half-width in z within which a parameter's effect on the fitted recordings stays
    below the model's accuracy: sqrt(sum_b c_b) / ||J_j||, c_b = (e_b^2 ms_signal) w_b^2
    the cost a model-form error of relative size e_b adds to block b, e_b the
    simulator's certified accuracy (noise.MODEL_FORM_FLOOR) or, where it is larger,
    the replay's own step error measured at the fitted values (`measured`). A value
    that cannot be told from its neighbours through model-form error is not claimed
    more precisely than that."""
    allowance = sum(_block_allowances(ctx, ev, measured).values())
    norms = np.sqrt(np.sum(J**2, axis=0))
    with np.errstate(divide="ignore"):
        return np.where(norms > 0, math.sqrt(allowance) / norms, np.inf)


def _sandwich_meat(r: np.ndarray, J: np.ndarray, slices) -> np.ndarray:
    """The sandwich's meat over the comparison blocks `slices`: sum_b tau_b v_b J_b^T J_b
    (v_b the residual's variance per sample, tau_b its integrated autocorrelation time)."""
    meat = np.zeros((J.shape[1], J.shape[1]))
    for sl in slices:
        rb, Jb = r[sl], J[sl]
        if len(rb) == 0:
            continue
        v = float(np.mean(rb**2))
        meat += _autocorr_time(rb) * v * (Jb.T @ Jb)
    return meat


def _block_allowances(ctx, ev, measured: dict) -> dict:
    """{(recording, signal): c_b}, c_b = (e_b^2 ms_signal) w_b^2 the cost a model-form error of
    relative size e_b adds to block b (e_b: the certified accuracy, or the measured step
    error where that is larger; _model_form_halfwidth)."""
    from .noise import MODEL_FORM_FLOOR

    out = {}
    for (i, sig), b in ev.blocks.items():
        w = ctx.targets[i].white[sig]
        e = max(MODEL_FORM_FLOOR, measured.get((i, sig), 0.0))
        out[i, sig] = (e**2) * w.signal_ms * b.weight**2
    return out


def step_error(ctx: Context, spec, *, indices, dt) -> dict:
    """The replay's own step error at `spec`: per block, 2 x RMS(y_dt - y_dt/2) / RMS(y)
    (band-limited; the scheme is first order where it matters, so the error at dt is
    about twice its change when the step is halved)."""
    a = ctx.replayer.predict([spec], list(indices), dt)[0]
    b = ctx.replayer.predict([spec], list(indices), 0.5 * dt)[0]
    out = {}
    for i, pa, pb in zip(indices, a, b):
        if pa is None or pb is None:
            continue
        tg = ctx.targets[i]
        for sig in tg.signals:
            ya = np.interp(tg.t, pa.t, getattr(pa, sig))
            yb = np.interp(tg.t, pb.t, getattr(pb, sig))
            d = tg.band.apply(tg.to_grid(ya - yb))
            ref = float(np.sqrt(np.mean(tg.band.apply(tg.to_grid(yb)) ** 2)))
            if ref > 0:
                out[i, sig] = 2.0 * float(np.sqrt(np.mean(d**2))) / ref
    return out


def _profile_jitter(ctx, result, knobs, z, sd, lo, hi, indices, dt, ssr0) -> tuple[np.ndarray, np.ndarray]:
    """Numerical roughness of the cost along each knob: (extra half-width, vertex offset) in z.

    A rolled-out model is not an exactly smooth function of its parameters
    (stick-slip at reversals, PWM edges crossing integration steps), so least
    squares can stop in a numerical dimple next to the smooth optimum. The cost
    is sampled at z + k d, k = -3..3, d = max(sd, 1 % of the value), and a
    parabola a (z - z_0)^2 + c fitted. If it is not convex the span is tripled;
    if its vertex lies at the edge of the span the samples move there and the
    span doubles (a line search; at most _PROFILE_ROUNDS rounds). The fit then moves to the
    vertex z_0, and the half-width
    sqrt(2 sigma_J / a) within which the scatter about the parabola (RMS
    sigma_J) can move an optimum is added in quadrature to the statistical
    95 % half-width."""
    out = np.zeros(len(knobs))
    offsets = np.zeros(len(knobs))
    hyps = list(result.hypotheses)
    for j, k in enumerate(knobs):
        if not np.isfinite(sd[j]):
            continue
        d = max(sd[j], 0.01 if k.log else 0.01 * max(abs(z[j]), 1e-2))
        centre, found = 0.0, False
        for _ in range(_PROFILE_ROUNDS):
            ks = [kk for kk in range(-3, 4) if lo[j] <= z[j] + centre + kk * d <= hi[j]]
            if len(ks) < 4:
                break
            values = []
            for kk in ks:
                v = list(result.values)
                v[j] = k.from_z(z[j] + centre + kk * d)
                values.append(v)
            evs = evaluate_values(ctx, result.spec_base, hyps, values, indices=indices, dt=dt)
            xs = np.array([centre + kk * d for kk in ks])
            ys = np.array([float(np.sum(ev.vector(ctx.targets) ** 2)) if not ev.failed else np.nan for ev in evs])
            ok = np.isfinite(ys)
            if ok.sum() < 4:
                break
            a, b, c = np.polyfit(xs[ok], ys[ok], 2)
            if a <= 0:
                d *= 3.0
                continue
            vertex = -b / (2 * a)
            scatter = float(np.sqrt(np.mean((ys[ok] - np.polyval([a, b, c], xs[ok])) ** 2)))
            lo_x, hi_x = xs[ok].min(), xs[ok].max()
            if vertex <= lo_x + 0.5 * d or vertex >= hi_x - 0.5 * d:   # walk on, faster
                centre = float(np.clip(vertex, lo_x, hi_x))
                offsets[j], out[j], found = centre, math.sqrt(2.0 * scatter / a), True
                d *= 2.0
                continue
            offsets[j], out[j], found = float(vertex), math.sqrt(2.0 * scatter / a), True
            break
        if not found:
            out[j] = 3 * d
    return out, offsets


def _fmt(v: float) -> str:
    return f"{v:.4g}" if math.isfinite(v) else ("inf" if v > 0 else "-inf")


# ------------------------------------------------------------ consistency ----
CONSISTENCY_P = 1e-3        # below this, the recordings disagree on a fitted value


@dataclass
class Consistency:
    """Do the recordings agree on a fitted value? One entry per knob of a fit.

    `estimates`: (recording index, value, 95 % half-width in z) per recording that
    carries information on the knob; `q` the heterogeneity statistic on `dof` degrees
    of freedom, `p` its chi-square tail probability."""

    knob: object
    estimates: list
    q: float
    dof: int
    p: float

    @property
    def consistent(self) -> bool:
        return self.dof < 1 or self.p >= CONSISTENCY_P


def consistency(ctx: Context, result: FitResult, *, indices, dt, model_form: dict | None = None) -> list:
    """Per-recording estimates of a fit's values and a test that they agree.

    A named effect that is the whole story has one value for every recording. A term
    it stands in for (a quadratic drag fitted as a viscous one, a second effect
    absorbed into the first) makes the value depend on the recording's amplitude,
    speed or band. Each recording i alone gives, from the fit's optimum z, the
    Gauss-Newton estimate z_i = z - (J_i^T J_i)^-1 J_i^T r_i, with the sandwich
    covariance of fit.py's intervals on its own blocks, the model-form allowance on
    its own blocks and the fit's profile roughness added in quadrature (variance s_i^2
    per knob, marginal). The recordings agree when the heterogeneity statistic

        Q = sum_i (z_i - zbar)^2 / s_i^2,   zbar = sum_i z_i / s_i^2 / sum_i 1 / s_i^2,

    is not in the upper CONSISTENCY_P tail of chi-square with (n - 1) degrees of
    freedom (Cochran's Q; n the recordings that carry information). Returns [] when
    the rollouts fail or fewer than two recordings are informative."""
    indices = list(indices)
    hyps = list(result.hypotheses)
    knobs = [h.knob for h in hyps]
    lo = np.array([k.z_bounds[0] for k in knobs])
    hi = np.array([k.z_bounds[1] for k in knobs])
    z = np.array([k.to_z(v) for k, v in zip(knobs, result.values)])
    points = fd_points(knobs, z, hi)
    zs = [z] + [zz for zz, _ in points]
    steps = [h for _, h in points]
    evs = evaluate_values(ctx, result.spec_base, hyps, [[k.from_z(float(v)) for k, v in zip(knobs, zz)]
                                                        for zz in zs], indices=indices, dt=dt)
    if any(ev.failed for ev in evs):
        return []
    r = evs[0].vector(ctx.targets)
    J = np.column_stack([(ev.vector(ctx.targets) - r) / h for ev, h in zip(evs[1:], steps)])
    rows: dict = {}
    allowance: dict = {}
    for key, sl in evs[0].block_slices(ctx.targets):
        i = key[1] if key[0] == "hf" else key[0]
        rows.setdefault(i, []).append(sl)
    for (i, _), c in _block_allowances(ctx, evs[0], model_form or {}).items():
        allowance[i] = allowance.get(i, 0.0) + c
    rough = np.array(result.profile_jitter_z or [0.0] * len(knobs), dtype=float) / 1.96
    per_knob = [[] for _ in knobs]
    for i, sls in rows.items():
        Ji = np.concatenate([J[sl] for sl in sls])
        ri = np.concatenate([r[sl] for sl in sls])
        JtJ = Ji.T @ Ji
        if len(ri) < 8 or not np.all(np.isfinite(JtJ)) or np.linalg.matrix_rank(JtJ) < len(knobs):
            continue
        bread = np.linalg.pinv(JtJ, rcond=1e-12)
        dz = -bread @ (Ji.T @ ri)
        cov = bread @ _sandwich_meat(r, J, sls) @ bread
        norms = np.sqrt(np.sum(Ji**2, axis=0))
        mf = np.where(norms > 0, math.sqrt(allowance.get(i, 0.0)) / np.maximum(norms, 1e-300), np.inf)
        for j in range(len(knobs)):
            var = float(cov[j, j]) + float(mf[j]) ** 2 + float(rough[j]) ** 2
            if not math.isfinite(var) or var <= 0:
                continue
            half = 1.96 * math.sqrt(var)
            if (knobs[j].log and half > 1.0) or (not knobs[j].log and half > 0.25 * (hi[j] - lo[j])):
                continue            # this recording says little about the knob
            per_knob[j].append((i, float(z[j] + dz[j]), half))
    out = []
    for j, k in enumerate(knobs):
        est = per_knob[j]
        if len(est) < 2:
            out.append(Consistency(k, est, 0.0, 0, 1.0))
            continue
        q, dof, p = cochran_q([e[1] for e in est], [e[2] for e in est])
        out.append(Consistency(k, [(i, k.from_z(v), h) for i, v, h in est], q, dof, p))
    return out


def cochran_q(estimates, half_widths) -> tuple[float, int, float]:
    """Cochran's heterogeneity test of estimates z_i with 95 % half-widths h_i
    (s_i = h_i / 1.96): Q = sum_i (z_i - zbar)^2 / s_i^2 about the inverse-variance
    mean zbar, its degrees of freedom n - 1 and its chi-square tail probability p
    (Cochran 1954, The combination of estimates from different experiments)."""
    from scipy.stats import chi2

    zi = np.asarray(estimates, dtype=float)
    wi = 1.0 / (np.asarray(half_widths, dtype=float) / 1.96) ** 2
    zbar = float(np.sum(wi * zi) / np.sum(wi))
    q = float(np.sum(wi * (zi - zbar) ** 2))
    dof = len(zi) - 1
    return q, dof, float(chi2.sf(q, dof))
