"""Discovered terms (docs/physics.md 12): the kinds' bases in C against their equations,
each plugin port against an effect of docs/physics.md 6 that is the same physics
written independently, the sensor dynamics against closed forms, and the terms' and
model files' bad input."""
import json
import math

import numpy as np
import pytest

from valve2d import PAPER, Effect, Run, Sine, simulate_batch
from valve2d.sim.cli import main as cli_main
from valve2d.sim.discovery import Term
from valve2d.sim.discovery.model_file import FORMAT, load
from valve2d.sim.discovery.sensor import lowpass, play
from valve2d.sim.discovery.terms import KINDS, native_basis
from valve2d.sim.errors import Valve2dError

# docs/physics.md 12.2, written out again (not imported): basis(u; p1, p2)
EQUATIONS = {
    "linear": lambda u, a, b: u, "abs": lambda u, a, b: abs(u), "square": lambda u, a, b: u * u,
    "signed_square": lambda u, a, b: u * abs(u), "cube": lambda u, a, b: u**3,
    "tanh": lambda u, a, b: math.tanh(u / a), "deadzone": lambda u, a, b: max(0.0, abs(u) - a) * math.copysign(1, u),
    "saturation": lambda u, a, b: max(-a, min(a, u)), "sine": lambda u, a, b: math.sin(a * u + b),
}


@pytest.mark.parametrize("kind", sorted(EQUATIONS))
def test_c_basis_is_the_equation_with_its_slope(kind):
    p1, p2 = (0.3, 0.7) if kind in ("tanh", "deadzone", "saturation", "sine") else (0.0, 0.0)
    for u in (-1.3, -0.25, 0.1, 0.45, 2.0):
        value, slope = native_basis(kind, u, p1, p2)
        assert value == pytest.approx(EQUATIONS[kind](u, p1, p2), rel=1e-12, abs=1e-15)
        h = 1e-6
        fd = (EQUATIONS[kind](u + h, p1, p2) - EQUATIONS[kind](u - h, p1, p2)) / (2 * h)
        assert slope == pytest.approx(fd, rel=1e-5, abs=1e-8)
        assert KINDS[kind].basis(np.array([u]), p1, p2)[0] == pytest.approx(value, rel=1e-12, abs=1e-15)


CMD = Sine(0.25 * PAPER.full_stroke, 80.0)


DT = 12.5e-6   # one step for both: the terms are first order (sim/model.py DISCOVERED_TIMESTEP_S)


def _runs(*runs):
    return simulate_batch([Run(CMD, 0.05, params, effects, experiment=exp, discovered=terms, dt=DT)
                           for params, effects, terms, exp in runs])


# (vocabulary effect or parameter change, the same physics as a discovered term, tolerance of the
# difference relative to the effect itself: exact where both act alike in the step; where the
# vocabulary has its own numerics (docs/physics.md 8: the frictions averaged over the velocity
# ramp in substeps, the coupling's twist at its exact frequency for k_t, the slide's exact tanh)
# and the term is explicit with a linear implicit slope, what that costs at this step, measured)
EQUIVALENT = {
    "load torque = constant spool torque": ((PAPER, (Effect("load_torque", {"T_L": 0.01}),)),
                                            Term("spool_torque", "sine", "time", -0.01, 0.0, math.pi / 2), 1e-12),
    "detent = 4Z rotor harmonic": ((PAPER, (Effect("detent_torque", {"T_d": 0.01}),)),
                                   Term("rotor_torque", "sine", "electrical_angle", -0.01, 4.0, 0.0), 1e-9),
    "rotary friction = spool tanh(theta'/0.01)": ((PAPER, (Effect("rotary_friction", {"T_f": 0.005}),)),
                                                  Term("spool_torque", "tanh", "theta_dot", -0.005, 0.01), 0.10),
    "clearance leakage = chamber flow -G_l p_c": ((PAPER, (Effect("clearance_leakage", {"G_l": 2e-12}),)),
                                                  Term("chamber_flow", "linear", "pressure", -2e-12), 1e-9),
    # the slide's Newton stops at a step below 1e-4 m/s and adds it (valve_step.c); its start carries
    # the last step's solution by the spring k_a but not by a term, so the two differ by that
    # leftover (about 1e-12 m on x)
    "axial spring = slide force -dk_a x": ((PAPER.replace(k_a=5e4), ()), Term("slide_force", "linear", "x", -4.8e4),
                                          1e-5),
    "softer coupling = coupling torque -dk_t twist": ((PAPER.replace(k_t=50.0), ()),
                                                      Term("coupling_torque", "linear", "twist", -50.0), 0.03),
    "sensor gain = linear x-sensor term": ((PAPER, (Effect("sensor_gain", {"k_x": 1.05}),)),
                                           Term("sensor_x", "linear", "measured", 0.05), 1e-12),
    # the slide's friction: exact tanh in the plugin's Newton step vs the term's linearly implicit slope
    "spool friction = slide tanh(x'/1e-4)": ((PAPER, (Effect("spool_friction", {"F_c": 20.0}),)),
                                             Term("slide_force", "tanh", "x_dot", -20.0, 1e-4), 0.05),
}


@pytest.mark.parametrize("case", sorted(EQUIVALENT))
def test_each_port_is_the_physics_of_an_equivalent_effect(case):
    (params, effects), term, tol = EQUIVALENT[case]
    ref, disc, nominal = _runs((params, effects, (), "digital"), (PAPER, (), (term,), "digital"),
                               (PAPER, (), (), "digital"))
    for sig in ("theta", "x"):
        effect = np.max(np.abs(getattr(ref, sig) - getattr(nominal, sig)))
        diff = np.max(np.abs(getattr(ref, sig) - getattr(disc, sig)))
        assert diff <= tol * effect + 1e-15, (sig, diff, effect)


def test_slide_and_chamber_ports_act_on_the_valve_rig_too():
    ref, disc = _runs((PAPER, (Effect("clearance_leakage", {"G_l": 2e-12}),), (), "valve"),
                      (PAPER, (), (Term("chamber_flow", "linear", "pressure", -2e-12),), "valve"))
    assert np.max(np.abs(ref.x - disc.x)) <= 1e-9 * np.max(np.abs(ref.x))


def test_rotor_torque_at_rest_is_the_stepper_balance():
    """A constant torque T on the rotor of a free spool: the rotor settles where the field
    balances it, T_m sin(Z (theta_m - theta_r)) + T = 0 -> theta_r = asin(T/T_m)/Z."""
    T = 0.05
    [r] = simulate_batch([Run(lambda t: 0.0 * np.asarray(t), 0.1, PAPER, (),
                              discovered=(Term("rotor_torque", "sine", "time", T, 0.0, math.pi / 2),))])
    assert r.rotor_angle[-1] == pytest.approx(math.asin(T / PAPER.T_m) / PAPER.Z, rel=1e-4)
    assert r.theta[-1] == pytest.approx(r.rotor_angle[-1], rel=1e-4)


def test_sensor_lowpass_bode_point_and_play_closed_form():
    fs, f = 100e3, 500.0
    t = np.arange(int(0.1 * fs)) / fs
    y = lowpass(t, np.sin(2 * np.pi * f * t), f)
    m = t > 0.05
    c = np.linalg.lstsq(np.column_stack([np.sin(2 * np.pi * f * t[m]), np.cos(2 * np.pi * f * t[m])]), y[m],
                        rcond=None)[0]
    assert math.hypot(*c) == pytest.approx(1 / math.sqrt(2), rel=1e-4)
    assert math.degrees(math.atan2(c[1], c[0])) == pytest.approx(-45.0, abs=0.02)
    # a sine of amplitude A through a play of half-width b: amplitude A - b, flat for 2b at each reversal
    A, b = 1.0, 0.2
    s = np.sin(np.linspace(0, 4 * np.pi, 4001))
    out = play(A * s, b)
    assert out[2000:].max() == pytest.approx(A - b, abs=1e-6)
    assert out[2000:].min() == pytest.approx(-(A - b), abs=1e-6)


@pytest.mark.parametrize("bad, message", [
    (dict(port="spool", kind="linear", variable="x"), "unknown port 'spool'"),
    (dict(port="spool_torque", kind="wiggle", variable="x"), "unknown kind 'wiggle'"),
    (dict(port="spool_torque", kind="linear", variable="y"), "unknown variable 'y'"),
    (dict(port="spool_torque", kind="play", variable="measured", p1=1e-3), "cannot act at the spool_torque port"),
    (dict(port="sensor_x", kind="linear", variable="x"), "takes the measured signal"),
    (dict(port="spool_torque", kind="tanh", variable="theta_dot", p1=0.0), "must be positive"),
    (dict(port="spool_torque", kind="linear", variable="x", coefficient=math.nan), "not a finite number"),
])
def test_term_refuses_what_it_cannot_be(bad, message):
    with pytest.raises(Valve2dError, match=message):
        Term(**{"coefficient": 1.0, **bad})


def test_term_dict_round_trip():
    for t in (Term("rotor_torque", "sine", "electrical_angle", 0.01, 2.0, 0.3),
              Term("sensor_theta", "play", "measured", 1.0, 1e-3),
              Term("spool_torque", "tanh", "theta_dot", -3e-3, 0.05)):
        assert Term.from_dict(json.loads(json.dumps(t.to_dict()))) == t


def _model(path, **over):
    data = {"format": FORMAT, "label": "discovered", "base": {"params": {"k_a": 3000.0}, "effects": []},
            "terms": [Term("spool_torque", "cube", "theta", -80.0).to_dict()]}
    data.update(over)
    path.write_text(json.dumps(data))
    return path


def test_model_file_replayed_by_simulate(tmp_path, capsys):
    f = _model(tmp_path / "m.json")
    model = load(f)
    assert model.terms == (Term("spool_torque", "cube", "theta", -80.0),) and model.params == {"k_a": 3000.0}
    out = tmp_path / "run.csv"
    assert cli_main(["simulate", "--sine", "0.5", "40", "--duration", "0.05", "--discovered", str(f),
                     "--out", str(out)]) == 0
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["params"]["k_a"] == 3000.0 and side["discovered"][0]["kind"] == "cube"
    cols = np.genfromtxt(out, delimiter=",", names=True)
    [ref] = simulate_batch([Run(Sine(0.5 * PAPER.full_stroke, 40.0), 0.05, PAPER.replace(k_a=3000.0),
                                discovered=model.terms)])
    assert np.allclose(cols["theta"], ref.theta, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("edit, message", [
    ({"format": "something"}, "'format' must be"),
    ({"label": "vocabulary"}, "'label' must be 'discovered'"),
    ({"terms": []}, "'terms' must be a non-empty list"),
    ({"terms": [{"port": "spool_torque", "kind": "cube", "variable": "theta"}]}, "term 1: missing 'coefficient'"),
    ({"terms": [{"port": "spool_torque", "kind": "tanh", "variable": "theta_dot", "coefficient": 1}]},
     "term 1: kind 'tanh' needs 'scale'"),
    ({"base": {"effects": [{"effect": "rotary_friction", "params": {"T_f": 5}}]}}, "outside its physical range"),
])
def test_model_file_bad_input_one_line(tmp_path, capsys, edit, message):
    f = _model(tmp_path / "m.json", **edit)
    rc = cli_main(["simulate", "--sine", "0.5", "40", "--discovered", str(f)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and err.startswith("valve2d: error: ")
    assert message in err and str(f) in err


def test_model_file_not_json(tmp_path, capsys):
    f = tmp_path / "m.json"
    f.write_text("{not json")
    assert cli_main(["simulate", "--sine", "0.5", "40", "--discovered", str(f)]) == 2
    assert "not valid JSON (line 1" in capsys.readouterr().err
