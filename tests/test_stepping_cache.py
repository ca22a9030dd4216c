"""simulate.Stepping (the drive inputs, schedules and thread pool a caller keeps between
`simulate_batch` calls) never changes a result: one command object replayed under every
parameter and effect the drive depends on must give, run for run, what the same runs give
without it. A key that missed one of them (tau_e, T, theta_v, the rest command, the
duration, the mode, the experiment, the substeps) would hand one run another's drive and
fail here."""
from __future__ import annotations

import numpy as np
import pytest

from valve2d.sim.commands import Sine
from valve2d.sim.effects import Effect
from valve2d.sim.parameters import PAPER
from valve2d.sim.simulate import Run, Stepping, simulate_batch

DT = 50e-6


def _variants(command):
    p = PAPER
    base = Run(command, 0.02, p, dt=DT)
    return [
        base,
        Run(command, 0.02, p, (Effect("coil_lag", {"tau_e": 8e-5}),), dt=DT),
        Run(command, 0.02, p, (Effect("coil_lag", {"tau_e": 2e-4}),), dt=DT),
        Run(command, 0.02, p.replace(T=0.6e-3), dt=DT),
        Run(command, 0.02, p.replace(theta_v=0.5 * p.theta_v), dt=DT),
        Run(command, 0.02, p, dt=DT, rest_command=0.1 * p.full_stroke),
        Run(command, 0.025, p, dt=DT),
        Run(command, 0.02, p, mode="smooth", dt=DT),
        Run(command, 0.02, p, experiment="valve", dt=DT),
        Run(command, 0.02, p, dt=0.5 * DT),
        # a friction on the rotation takes two substeps a step: a wider array of inputs
        Run(command, 0.02, p, (Effect("rotary_friction", {"T_f": 5e-3}),), dt=DT),
        Run(command, 0.02, p, (Effect("rotary_friction", {"T_f": 5e-3}),), experiment="valve", dt=DT),
    ]


def _same(a, b):
    for name in ("t", "u", "theta", "x", "theta_true", "x_true", "field_angle", "command_angle", "rotor_angle",
                 "chamber_pressure", "slips"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_a_kept_drive_never_changes_a_result():
    command = Sine(0.3 * PAPER.full_stroke, 120.0)
    runs = _variants(command)
    plain = simulate_batch(runs)
    stepping = Stepping()
    first = simulate_batch(runs, stepping=stepping)
    # again, one by one and in reverse order: every drive now comes from the cache
    again = [simulate_batch([run], stepping=stepping)[0] for run in reversed(runs)][::-1]
    for p, f, g in zip(plain, first, again):
        _same(p, f)
        _same(p, g)
    stepping.close()


def test_another_command_object_is_another_drive():
    stepping = Stepping()
    a = simulate_batch([Run(Sine(0.3 * PAPER.full_stroke, 120.0), 0.02, dt=DT)], stepping=stepping)[0]
    b = simulate_batch([Run(Sine(0.2 * PAPER.full_stroke, 120.0), 0.02, dt=DT)], stepping=stepping)[0]
    ref = simulate_batch([Run(Sine(0.2 * PAPER.full_stroke, 120.0), 0.02, dt=DT)])[0]
    _same(b, ref)
    assert not np.array_equal(a.u, b.u)


def test_shared_outputs_are_read_only_and_the_cache_is_bounded():
    stepping = Stepping(max_bytes=1)
    command = Sine(0.3 * PAPER.full_stroke, 120.0)
    for run in _variants(command)[:4]:
        res = simulate_batch([run], stepping=stepping)[0]
        with pytest.raises(ValueError):
            res.u[0] = 1.0
        assert len(stepping._drives) == 1        # over budget: only the latest entry stays
    stepping.close()


def test_trace_only_reads_the_same_trace():
    """simulate_batch(trace_only=True), the diagnosis's replay, reads t, theta_true, x_true and
    the slips out of the same rollout state as the full read-out, bit for bit."""
    runs = _variants(Sine(0.3 * PAPER.full_stroke, 150.0))
    full = simulate_batch(runs)
    lean = simulate_batch(runs, trace_only=True)
    for a, b in zip(full, lean):
        for name in ("t", "theta_true", "x_true", "slips"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
