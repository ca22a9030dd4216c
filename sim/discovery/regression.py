"""Sensitivity columns and sparse regression (docs/physics.md 12.5).

The residual's equation error is never formed by differentiating noisy data.
For each candidate term phi_k at its port, the output sensitivity

    psi_k = d(r)/d(c_k) at c = 0  ~  (r(c_k = eps_k) - r(0)) / eps_k

is one rollout of the model with a small coefficient on that term: the
linearised response of the whole valve (stepper, coupling, bridge, sensors) to
that term along its own trajectory, band-limited, aligned and weighted exactly
as the residual r (residuals.Evaluation.vector, time-domain blocks: the noise-whitened comparison,
each frequency weighed by the block's noise spectrum). The
residual is then regressed on the columns,

    min_c || r0 + Psi c ||^2,

sparsely, by sequentially thresholded least squares (STLSQ, Brunton et al.
2016, as pysindy's STLSQ: ridge-regularised least squares on unit-norm
columns, repeatedly thresholded), with the threshold on each group's marginal
contribution to the fit (stlsq). A group is a term, or a harmonic's sine and
cosine together. Written here rather than taken from pysindy: pysindy's
optimizers would take the precomputed matrix, but they threshold single
columns (no groups) and by coefficient size (which collinear columns defeat),
and the rest of pysindy (libraries of functions of
differentiated data) is what this design avoids; STLSQ itself is a dozen lines.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..diagnosis.residuals import evaluate_many

STLSQ_THRESHOLD = 0.08     # a group must add (8 %)^2 of ||r0||^2 to the fit to stay
STLSQ_RIDGE = 1e-2         # on unit-norm columns: damps directions of near-collinear columns
MAX_TERMS = 2              # per candidate model


def td_vector(ev, targets) -> np.ndarray:
    """The time-domain part of Evaluation.vector (the high-band power blocks are not
    linear in the coefficients)."""
    v = ev.vector(targets)
    parts = [v[sl] for key, sl in ev.block_slices(targets) if key[0] != "hf"]
    return np.concatenate(parts) if parts else np.zeros(0)


def block_rows(ev, targets) -> dict:
    """Row slices of td_vector per (recording index, signal)."""
    return {key: sl for key, sl in ev.block_slices(targets) if key[0] != "hf"}


@dataclass
class Columns:
    """Sensitivity columns of the candidates on one split."""

    indices: list            # recording indices
    r0: np.ndarray           # the base model's weighted residual (td_vector)
    psi: np.ndarray          # (rows, candidates): d r / d c
    rows: dict               # (i, sig) -> slice
    failed: list             # candidates whose probe run could not be simulated


def sensitivity_columns(replayer, targets, base, candidates, indices, r0_eval, dt) -> Columns:
    """psi_k for every candidate on `indices` (one batch of rollouts at step `dt`); the
    base evaluation `r0_eval` (at the certified step) gives the regressand r0."""
    specs = [base] + [base.with_terms([c.term]) for c in candidates]
    evs = evaluate_many(targets, replayer.predict(specs, list(indices), dt), list(indices), full=False)
    v0 = td_vector(evs[0], targets)
    psi = np.zeros((len(v0), len(candidates)))
    failed = []
    for k, (c, ev) in enumerate(zip(candidates, evs[1:])):
        if ev.failed:
            failed.append(k)
            continue
        psi[:, k] = (td_vector(ev, targets) - v0) / c.probe
    return Columns(list(indices), td_vector(r0_eval, targets), psi, block_rows(r0_eval, targets), failed)


def stlsq(psi: np.ndarray, r0: np.ndarray, groups: list, threshold: float = STLSQ_THRESHOLD,
          ridge: float = STLSQ_RIDGE, max_groups: int = MAX_TERMS) -> dict:
    """Sequentially thresholded least squares over groups of columns.

    Solves psi c ~ -r0 (ridge-regularised, columns scaled to unit norm). The threshold
    is on each group's marginal contribution, the residual energy that dropping it (and
    refitting the rest) would add, rather than on the size of its coefficients: two
    nearly collinear columns can carry large opposite coefficients that explain nothing.
    While a group contributes less than threshold^2 * ||r0||^2, the weakest is dropped
    and the rest refitted; then the weakest are dropped down to `max_groups`.
    Returns {group: [column indices]} of the survivors."""
    b = -r0
    bb = float(b @ b)
    norms = np.linalg.norm(psi, axis=0)
    usable = [k for k in range(psi.shape[1]) if norms[k] > 0]
    if bb == 0 or not usable:
        return {}
    A = psi[:, usable] / norms[usable]
    G = A.T @ A
    g = A.T @ b
    where = {k: j for j, k in enumerate(usable)}
    active: dict = {}
    for k in usable:
        active.setdefault(groups[k], []).append(k)

    def explained(members) -> float:
        js = [where[k] for gr in members for k in active[gr]]
        if not js:
            return 0.0
        sol = np.linalg.solve(G[np.ix_(js, js)] + ridge * np.eye(len(js)), g[js])
        return float(g[js] @ sol)

    while active:
        total = explained(active)
        contrib = {gr: total - explained([o for o in active if o != gr]) for gr in active}
        weakest = min(contrib, key=contrib.get)
        if contrib[weakest] >= threshold**2 * bb and len(active) <= max_groups:
            break
        del active[weakest]
    return active


def least_squares(psi: np.ndarray, r0: np.ndarray, cols: list) -> tuple[np.ndarray, float]:
    """Coefficients c (natural units) of the columns `cols` and the share of ||r0||^2
    they remove."""
    A = psi[:, cols]
    norms = np.linalg.norm(A, axis=0)
    An = A / np.where(norms > 0, norms, 1.0)
    xi, *_ = np.linalg.lstsq(An, -r0, rcond=1e-10)
    c = xi / np.where(norms > 0, norms, 1.0)
    rest = r0 + A @ c
    base = float(r0 @ r0)
    return c, (1.0 - float(rest @ rest) / base) if base > 0 else 0.0


def explained_share(psi: np.ndarray, r0: np.ndarray, cols: list, c: np.ndarray) -> float:
    base = float(r0 @ r0)
    rest = r0 + psi[:, cols] @ c
    return (1.0 - float(rest @ rest) / base) if base > 0 else 0.0


def correlation(a: np.ndarray, b: np.ndarray) -> float:
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    return float(a @ b) / (na * nb) if na > 0 and nb > 0 else 0.0
