"""Units and scale at the user's edge (docs/physics.md section 11).

Every signal a user gives is held against the valve's own scale before any work:

- a **command** (an amplitude, a command file's `u`, the imposed `theta` of a
  `valve` experiment, a recording's `u`) must stay within the full stroke
  `N_0*dtheta`; beyond it, it is refused from every source with the value and
  the stroke named (one rule: nothing is clipped);
- a **measured** spool angle may exceed the stroke (overshoot, an offset, a
  sensor gain) but not `MEASURED_MARGIN` times it; a measured displacement not
  `MEASURED_MARGIN` times the servo-screw stroke `R*tan(beta)*N_0*dtheta`.

When a refused signal would fit once read in another unit (degrees for an angle,
millimetres or micrometres for a displacement) the message says so. The scale
decides, so the detection works at any stroke where the units differ by more
than the margin: degrees are told from radians for a command above
pi/180 = 1.75 % of the full stroke (below that a command in degrees is a valid
command in radians) and for a measured angle above 3.5 %; millimetres from
metres for a displacement above 0.2 % of the stroke.
"""
from __future__ import annotations

import math

import numpy as np

from .errors import Valve2dError

__all__ = ["MEASURED_MARGIN", "check_command", "check_command_fraction", "check_measured_angle",
           "check_measured_displacement"]

MEASURED_MARGIN = 2.0
_RELATIVE_SLACK = 1e-6     # a command written at the stroke with 10 digits stays accepted
_DEG = math.pi / 180.0


def _stroke_text(stroke: float) -> str:
    return f"the full stroke N_0*dtheta = {stroke:.4g} rad ({math.degrees(stroke):.3g} deg)"


def _peak(values) -> tuple[float, int]:
    v = np.abs(np.asarray(values, dtype=float))
    i = int(np.argmax(v)) if v.size else 0
    return (float(v[i]) if v.size else 0.0), i


def check_command_fraction(fraction: float, stroke: float, what: str) -> float:
    """An amplitude given as a fraction of the full stroke: in (0, 1]."""
    if not math.isfinite(fraction) or fraction <= 0.0:
        raise Valve2dError(f"{what} = {fraction:g} must be a fraction of the full stroke in (0, 1]")
    if fraction > 1.0 + _RELATIVE_SLACK:
        raise Valve2dError(f"{what} = {fraction:g} is {fraction:g} x {_stroke_text(stroke)}: "
                           f"a command beyond the full stroke is refused (amplitudes are fractions in (0, 1])")
    return float(fraction)


def check_command(values, stroke: float, where: str, row_of=None) -> None:
    """A command signal [rad] must stay within the full stroke.

    `where` names the source (file and column); `row_of(i)` turns a sample
    index into the row number quoted in the message."""
    big, i = _peak(values)
    if big <= stroke * (1.0 + _RELATIVE_SLACK):
        return
    row = f" at row {row_of(i)}" if row_of else ""
    msg = (f"{where} reaches {big:.4g} rad{row}, {big / stroke:.3g} x {_stroke_text(stroke)}: "
           f"a command beyond the full stroke is refused")
    if big * _DEG <= stroke:
        share = 100.0 * big * _DEG / stroke
        lead = "it looks like degrees" if big > MEASURED_MARGIN * stroke else "if it is in degrees"
        msg += f" ({lead}: {big:.4g} deg would be {share:.3g} % of the stroke; angles must be in radians)"
    raise Valve2dError(msg)


def check_measured_angle(values, stroke: float, where: str, row_of=None) -> None:
    """A measured spool angle [rad] within MEASURED_MARGIN x the full stroke."""
    big, i = _peak(values)
    if big <= MEASURED_MARGIN * stroke:
        return
    row = f" at row {row_of(i)}" if row_of else ""
    msg = (f"{where} reaches {big:.4g} rad{row}, {big / stroke:.3g} x {_stroke_text(stroke)}: "
           f"implausible for the spool angle")
    if big * _DEG <= MEASURED_MARGIN * stroke:
        msg += " (it looks like degrees: angles must be in radians)"
    raise Valve2dError(msg)


def check_measured_displacement(values, x_stroke: float, where: str, row_of=None) -> None:
    """A measured spool displacement [m] within MEASURED_MARGIN x the servo-screw stroke."""
    big, i = _peak(values)
    if big <= MEASURED_MARGIN * x_stroke:
        return
    row = f" at row {row_of(i)}" if row_of else ""
    msg = (f"{where} reaches {big:.4g} m{row}, {big / x_stroke:.3g} x the spool's stroke "
           f"R*tan(beta)*N_0*dtheta = {x_stroke:.4g} m: implausible for a spool displacement")
    for unit, factor in (("millimetres", 1e-3), ("micrometres", 1e-6)):
        if big * factor <= MEASURED_MARGIN * x_stroke:
            msg += f" (it looks like {unit}: x must be in metres)"
            break
    raise Valve2dError(msg)
