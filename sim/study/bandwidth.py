"""The -3 dB bandwidth of many valves by a bracketing search of sine dwells.

A full `valve2d bode` sweep spends 30 dwells per amplitude to find one
crossing; a tolerance study of 1000 valves at two strokes cannot. Each
(valve, stroke) here runs its own search, and the dwells of all searches of a
round go to one `simulate_batch` call (MuJoCo rollout threads):

1. bracket: dwells at f0 / 1.05 and f0 * 1.05 around the corrected linear
   theory's f_-3dB (`theory.predicted_response` on a log grid), widened geometrically
   (x 1.25, 1.6, 2.4, 4, 8, 16, 16, ...) until the gain is above -3 dB at the lower end and
   below it at the upper one, between 1 Hz and 0.95 of the Nyquist frequency
   1/(2T) (the default sweep's top);
2. secant: while the bracket is wider than 5 %, one dwell at the crossing of
   the straight line through its ends (gain in dB against log f);
3. stencil: dwells at f* (1 +- 2 %), f* (1 +- 4 %) around the estimate f*;
   the bandwidth is the -3 dB root of the least-squares line of gain [dB]
   against log f through every dwell within 5 % of f*.

Every dwell is the same measurement as the bode sweep's (sim/frequency.py:
`plan_runs` plans it, `analyse` fits its first harmonics over whole periods
commensurate with T): a requested frequency is moved to the nearest N/(M T),
so neighbouring dwells are 2-3 % apart near 200 Hz and the search stops there.

Why a line through several dwells rather than the two that bracket -3 dB: the
sampled controller makes the gain a slightly rough function of frequency
(measured on the default valve at 25 % stroke: +-0.1 dB from dwell to dwell;
the dwell at exactly 9 samples per period, 222.2 Hz, sits 0.08 dB below its
neighbours), which is 1 % in f_-3dB. The fit averages it out, and makes the
bandwidth a smooth function of the valve's parameters (which the study's
sensitivities need).

What is found is the crossing nearest the theory's estimate; the gain below the
bracket is not checked (a valve whose gain dips below -3 dB at a lower
frequency and recovers would be misread). Each result counts its dwells and the
teeth its dwells lost.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from ..frequency import DEFAULT_F_MAX_NYQUIST_FRACTION, analyse, plan_runs

LEVEL_DB = -3.0
BRACKET_FACTOR = 1.05          # first dwells at f0 / 1.05 and f0 * 1.05
WIDEN_FACTORS = (1.25, 1.6, 2.4, 4.0, 8.0, 16.0)   # the last one repeats
MAX_WIDEN_ROUNDS = 12
SECANT_UNTIL = 1.05            # bracket ratio hi/lo below which the secant stops
MAX_SECANT_ROUNDS = 4
STENCIL = (-0.04, -0.02, 0.02, 0.04)
FIT_SPAN = 0.05                # dwells within +-5 % of f* enter the line fit
F_MIN_HZ = 1.0


@dataclass(frozen=True)
class BandwidthResult:
    f_3db_hz: float            # NaN if not found between F_MIN_HZ and the top
    dwells: int
    slips: int                 # teeth lost over all the search's dwells
    note: str = ""             # why f_3db_hz is NaN, if it is


@dataclass
class BandwidthSearch:
    """The search of one valve at one stroke (a state machine driven by `rounds`)."""

    params: object
    effects: tuple
    amplitude_frac: float
    mode: str
    dt: float | None
    f_start: float
    points: dict = field(default_factory=dict)    # actual frequency [Hz] -> gain [dB]
    slips: int = 0
    stage: str = "bracket"
    widen: int = 0
    secant_rounds: int = 0
    result: BandwidthResult | None = None

    @property
    def f_top(self) -> float:
        return DEFAULT_F_MAX_NYQUIST_FRACTION * 0.5 / self.params.T

    def plan(self, f_hz: float):
        """(run, (amplitude, Dwell)) of a dwell near f_hz (moved to N/(M T) by `plan_runs`)."""
        f = min(max(f_hz, F_MIN_HZ), self.f_top)
        runs, meta, _ = plan_runs(self.params, self.effects, [self.amplitude_frac], [f], experiment="digital",
                                  mode=self.mode, dt=self.dt)
        return runs[0], meta[0]

    def _new(self, freqs) -> list:
        planned, seen = [], set(self.points)
        for f in freqs:
            run, meta = self.plan(f)
            key = meta[1].frequency_hz
            if key not in seen:
                seen.add(key)
                planned.append((run, meta))
        return planned

    def _bracket(self):
        """The lowest adjacent pair (lo, hi) of dwells with gain(lo) >= -3 dB > gain(hi)."""
        fs = sorted(self.points)
        for lo, hi in itertools.pairwise(fs):
            if self.points[lo] >= LEVEL_DB > self.points[hi]:
                return lo, hi
        return None

    def _secant(self, lo: float, hi: float) -> float:
        return crossing(lo, self.points[lo], hi, self.points[hi])

    def requests(self) -> list:
        """The dwells of the next round ([] once `result` is set)."""
        while self.result is None:
            planned = self._requests_of_stage()
            if planned:
                return planned
        return []

    def _requests_of_stage(self) -> list:
        if self.stage == "bracket":
            if not self.points:
                return self._new([self.f_start / BRACKET_FACTOR, self.f_start * BRACKET_FACTOR])
            if self._bracket() is not None:
                self.stage = "secant"
                return []
            fs = sorted(self.points)
            if self.widen >= MAX_WIDEN_ROUNDS:
                return self._finish_not_found("the search did not bracket -3 dB")
            k = WIDEN_FACTORS[min(self.widen, len(WIDEN_FACTORS) - 1)]
            self.widen += 1
            if self.points[fs[0]] < LEVEL_DB:           # already below -3 dB: go down
                return self._new([fs[0] / k]) or self._finish_not_found(
                    f"gain below -3 dB already at {fs[0]:.4g} Hz")
            return self._new([fs[-1] * k]) or self._finish_not_found(   # the top reached
                f"gain above -3 dB up to {fs[-1]:.4g} Hz")
        if self.stage == "secant":
            lo, hi = self._bracket()
            if hi / lo > SECANT_UNTIL and self.secant_rounds < MAX_SECANT_ROUNDS:
                self.secant_rounds += 1
                planned = self._new([self._secant(lo, hi)])
                if planned:
                    return planned
            self.stage = "stencil"
            return []
        if self.stage == "stencil":
            lo, hi = self._bracket()
            centre = self._secant(lo, hi)
            self.stage = "fit"
            return self._new([centre * (1.0 + s) for s in STENCIL])
        self._finish_fit()
        return []

    def _finish_not_found(self, why: str) -> list:
        self.result = BandwidthResult(math.nan, len(self.points), self.slips, why)
        return []

    def _finish_fit(self) -> None:
        lo, hi = self._bracket()
        centre = self._secant(lo, hi)
        fs = np.array(sorted(f for f in self.points if abs(math.log(f / centre)) <= math.log1p(FIT_SPAN)))
        estimate = centre
        if fs.size >= 3:
            x = np.log(fs / centre)
            slope, intercept = np.polyfit(x, [self.points[f] for f in fs], 1)
            if slope < 0:
                root = (LEVEL_DB - intercept) / slope
                if x[0] <= root <= x[-1]:
                    estimate = centre * math.exp(root)
        self.result = BandwidthResult(float(estimate), len(self.points), self.slips)

    def record(self, meta, result) -> None:
        """Take in one finished dwell (`result` from `simulate_batch`)."""
        sweep = analyse([result], [meta], self.params, self.effects, "digital", self.mode, result.dt)
        self.add(meta[1].frequency_hz, float(sweep.gain_db[0]), int(sweep.slips[0]))

    def add(self, frequency_hz: float, gain_db: float, slips: int = 0) -> None:
        """Take in the gain of a dwell at `frequency_hz` (a frequency `plan` returned)."""
        self.points[frequency_hz] = gain_db
        self.slips += slips


def start_frequency(params, amplitude_frac: float, points: int = 64) -> float:
    """Where the corrected linear theory (sim/theory.py `predicted_response`, on a log grid
    of `points` frequencies from 1 Hz to the top) first falls below -3 dB, interpolated
    in log f; a fifth of the Nyquist frequency where it does not."""
    from ..theory import predicted_response

    f_top = DEFAULT_F_MAX_NYQUIST_FRACTION * 0.5 / params.T
    freqs = np.geomspace(F_MIN_HZ, f_top, points)
    try:
        gain = 20.0 * np.log10(np.abs(predicted_response(params, amplitude_frac, freqs, "corrected")))
    except (ValueError, ArithmeticError):
        return 0.1 / params.T
    below = np.nonzero(gain < LEVEL_DB)[0]
    if below.size == 0 or below[0] == 0:
        return 0.1 / params.T
    k = below[0]
    return crossing(freqs[k - 1], gain[k - 1], freqs[k], gain[k])


def crossing(f0: float, g0: float, f1: float, g1: float) -> float:
    """The -3 dB crossing of the straight line through (log f0, g0) and (log f1, g1) [dB]."""
    w = (LEVEL_DB - g0) / (g1 - g0)
    return math.exp(math.log(f0) + w * (math.log(f1) - math.log(f0)))
