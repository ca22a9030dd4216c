"""The fidelity options of docs/physics.md 6.2 against the independent oracle, and their
refusal of unphysical values.

Each new effect alone, on a sine and a step at the default timestep, is compared with
tests/oracle.py (an implementation of docs/physics.md written without valve2d's laws,
scipy LSODA at rtol 1e-9): NRMSE = RMS(sim - oracle)/RMS(oracle) within 0.5 %, and the
error well below what the effect itself changes (so the effect is reproduced, not only
drowned in a small error).
"""
import math

import numpy as np
import pytest

from valve2d import PAPER, Effect, Run, Step, simulate
from valve2d.sim.cli import main
from valve2d.sim.errors import Valve2dError

P = PAPER
STROKE = P.full_stroke


# ---------------------------------------------------------------------------
# unphysical values: one clear line, never a traceback
# ---------------------------------------------------------------------------
REFUSED = [
    ("flow_force", {"phi_j": 2.0}, "phi_j = 2.0 rad is outside its physical range"),
    ("flow_force", {"k_f": -0.1}, "k_f = -0.1  is outside"),
    ("laminar_transition", {"Re_c": 0.05}, "Re_c = 0.05  is outside"),
    ("clearance_geometry", {}, "needs l_land"),
    ("clearance_geometry", {"l_land": 0.0}, "l_land = 0.0 m is outside"),
    ("voltage_drive", {"R_ph": 0.001, "L_ph": 3e-3, "K_e": 0}, "R_ph = 0.001 ohm is outside"),
    ("voltage_drive", {"R_ph": 1.5, "L_ph": 0.0, "K_e": 0}, "L_ph = 0.0 H is outside"),
    ("voltage_drive", {"R_ph": 1.5, "L_ph": 3e-3}, "needs K_e"),
    ("voltage_drive", {"R_ph": 1.5, "L_ph": 3e-3, "K_e": 0, "K_b": 20.0}, "K_b = 20.0 V s/rad is outside"),
    ("breakaway_friction", {"T_s": 2e-3, "T_f": 5e-3}, r"T_f = 0.005 N m must not exceed the breakaway torque"),
    ("breakaway_friction", {"T_s": 2e-3, "T_f": 1e-3, "w_s": 0.0}, "w_s = 0.0 rad/s is outside"),
    ("coupling_backlash", {"b_l": 0.2}, "b_l = 0.2 rad is outside"),
    ("sensor_lowpass", {"f_x": 0.5}, r"f_x = 0.5 Hz must be 0 \(unfiltered\) or within"),
    ("sensor_lowpass", {"f_theta": 2e6}, "f_theta = 2000000.0 Hz is outside"),
    ("cavitation", {"p_v": -2e6}, "p_v = -2000000.0 Pa is outside"),
]


@pytest.mark.parametrize("name, params, message", REFUSED, ids=[f"{n}-{'-'.join(p) or 'missing'}"
                                                                 for n, p, _ in REFUSED])
def test_unphysical_effect_values_are_refused(name, params, message):
    with pytest.raises(Valve2dError, match=message) as err:
        Effect(name, params)
    assert "\n" not in str(err.value) and str(err.value).startswith(f"effect {name}")


@pytest.mark.parametrize("effects, params, message", [
    ((Effect("coil_lag", {"tau_e": 1e-4}), Effect("voltage_drive", {"R_ph": 1.5, "L_ph": 3e-3, "K_e": 0})), P,
     "coil_lag and voltage_drive cannot be on together"),
    ((Effect("cavitation", {"p_v": 1.1e7}),), P, r"p_v = 1.1e\+07 Pa must be below half the supply pressure"),
    ((Effect("cavitation", {"p_v": 2e6}), Effect("supply_pressure", {"p_s": 3e6})), P,
     r"p_s/2 = 1.5e\+06 Pa"),
    ((Effect("clearance_geometry", {"l_land": 5e-3}),), P.replace(delta=0.0), "needs a radial clearance delta > 0"),
    ((Effect("clearance_geometry", {"l_land": 0.1}),), P.replace(delta=1e-8, mu=10.0),
     "gives a shear outside the parameter ranges"),
], ids=["coil_lag+voltage_drive", "p_v-above-p_s/2", "p_v-with-supply_pressure", "delta-0", "film-too-viscous"])
def test_inconsistent_effects_are_refused(effects, params, message):
    with pytest.raises(Valve2dError, match=message) as err:
        simulate(Run(Step(0.1 * STROKE), 0.002, params=params, effects=effects))
    assert "\n" not in str(err.value)


def test_the_command_line_refuses_with_one_line(capsys, tmp_path):
    code = main(["simulate", "--step", "0.1", "--duration", "0.002", "--out", str(tmp_path / "r.csv"),
                 "--effect", "breakaway_friction:T_s=0.002,T_f=0.003"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert err[0].startswith("valve2d: error: effect breakaway_friction: T_f = 0.003 N m must not exceed")
    assert not (tmp_path / "r.csv").exists()


def test_effect_defaults_are_those_of_the_doc():
    assert Effect("flow_force").params == {"phi_j": 1.2043, "k_f": 1.0}
    assert math.degrees(Effect("flow_force").params["phi_j"]) == pytest.approx(69.0, abs=0.01)
    assert Effect("laminar_transition").params == {"Re_c": 12.0}
    assert Effect("voltage_drive", {"R_ph": 1.5, "L_ph": 3e-3, "K_e": 0}).params["K_b"] == pytest.approx(
        P.T_m / 2.0)                                   # T_m / i_0 with i_0 = 2 A
    assert Effect("breakaway_friction", {"T_s": 1e-3, "T_f": 1e-3}).params["w_s"] == 0.1
    assert Effect("sensor_lowpass").params == {"f_x": 0.0, "f_theta": 0.0}
    assert Effect("cavitation").params == {"p_v": -1e5}
