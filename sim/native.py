"""Load the compiled valve2d library: the MuJoCo plugin and the C physics laws.

The library (built by `pip install`, see setup.py) links to MuJoCo's own
libmujoco; that library is first made globally visible so the plugin's
constructor registers "valve2d.valve" with the very MuJoCo the bindings use.
"""
from __future__ import annotations

import ctypes
import functools
import importlib.machinery
import os
from pathlib import Path

import mujoco

_HERE = Path(__file__).resolve().parent


def _library_path() -> Path:
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        candidate = _HERE / f"_valve_native{suffix}"
        if candidate.exists():
            return candidate
    raise ImportError(
        "valve2d's compiled plugin is missing: install the package with "
        "`pip install .` (or run `make install`) so that it is built"
    )


@functools.cache
def library() -> ctypes.CDLL:
    root = Path(mujoco.__file__).resolve().parent
    libs = sorted(p for p in os.listdir(root) if p.startswith("libmujoco.so"))
    ctypes.CDLL(str(root / libs[0]), mode=ctypes.RTLD_GLOBAL)
    lib = ctypes.CDLL(str(_library_path()), mode=ctypes.RTLD_GLOBAL)
    _declare(lib)
    return lib


DISCREPANCY_PORTS = ("rotor", "spool", "slide", "chamber", "coupling")   # V2D_PORT_* order


class DiscrepancyInput(ctypes.Structure):
    """v2d_discrepancy_input of valve_discrepancy.h."""

    _fields_ = [(n, ctypes.c_double) for n in ("theta", "theta_dot", "rotor", "rotor_dot", "x", "x_dot",
                                               "pressure", "field_angle", "current_a", "current_b", "time",
                                               "lead", "cos_beta", "h0", "r_d")] + [("Z", ctypes.c_int)]


class DiscrepancyOutput(ctypes.Structure):
    """v2d_discrepancy_output of valve_discrepancy.h."""

    _fields_ = [("port", ctypes.c_double * len(DISCREPANCY_PORTS)),
                ("slope", ctypes.c_double * len(DISCREPANCY_PORTS))]


class BridgeParams(ctypes.Structure):
    _fields_ = [(n, ctypes.c_double) for n in ("R", "r_d", "beta", "h0", "C_d", "rho", "p_s", "G_l",
                                               "cos_beta", "Re_c", "mu", "jet_coef")]


def _declare(lib: ctypes.CDLL) -> None:
    d, p = ctypes.c_double, ctypes.POINTER
    sig = {
        "v2d_crescent_area": (d, [d, d]),
        "v2d_crescent_chord": (d, [d, d]),
        "v2d_opening_heights": (None, [p(BridgeParams), d, p(d), p(d)]),
        "v2d_orifice_flow": (d, [d, d, d, d]),
        "v2d_chamber_net_inflow": (d, [p(BridgeParams), d, d, p(d)]),
        "v2d_chamber_pressure": (d, [p(BridgeParams), d, d, d, p(d)]),
        "v2d_chamber_flow_gain": (d, [p(BridgeParams), d, d]),
        "v2d_bridge_operating_point": (d, [p(BridgeParams), d, d, d, p(d), p(d)]),
        "v2d_chamber_pressure_step": (d, [p(BridgeParams), d, d, d, d, d, d]),
        "v2d_stepper_torque": (d, [d, ctypes.c_int, d, d, d]),
        "v2d_coulomb": (d, [d, d, d, p(d)]),
        "v2d_crescent_perimeter": (d, [d, d]),
        "v2d_orifice_flow_laminar": (d, [d, d, d, d, d, d, d]),
        "v2d_jet_force": (d, [p(BridgeParams), d, d, p(d), p(d)]),
        "v2d_cavitating_pressure": (d, [p(BridgeParams), d, d, d, d, d, d, p(d), p(d), p(d)]),
        "v2d_chamber_pressure_step_cavitating": (d, [p(BridgeParams), d, d, d, d, d, d, d, d, p(d)]),
        "v2d_breakaway_friction": (d, [d, d, d, d, p(d)]),
        "v2d_dead_zone": (d, [d, d]),
        "v2d_clearance_geometry": (None, [d, d, d, d, p(d), p(d), p(d)]),
        "v2d_phase_currents": (None, [d, d, p(d), p(d), p(d), p(d), p(d)]),
        "v2d_back_emf": (None, [d, ctypes.c_int, d, d, p(d)]),
        "v2d_discrepancy_eval": (ctypes.c_int, [p(d), ctypes.c_int, p(DiscrepancyInput), p(DiscrepancyOutput)]),
        "v2d_plugin_nstate": (ctypes.c_int, []),
        "v2d_dead_zone_hat_correction": (d, [d, d, d]),
        "v2d_fixed_step_run": (ctypes.c_int, [ctypes.c_void_p, ctypes.c_int, p(d), ctypes.c_int, p(d), p(d),
                                              p(d)]),
        "v2d_model_params": (ctypes.c_int, [ctypes.c_void_p, ctypes.c_void_p]),
        "v2d_valve_params_size": (ctypes.c_int, []),
        "v2d_no_time": (d, []),
        "v2d_valve_rhs": (None, [ctypes.c_void_p, d, p(d), p(d)]),
        "v2d_coulomb_work": (d, [d, d, d]),
        "v2d_breakaway_friction_work": (d, [d, d, d, d]),
        "v2d_twist_armature": (d, [d, d, d, d, p(d)]),
        "v2d_phasor_hat_means": (None, [p(d), p(d), ctypes.c_int, ctypes.c_int, d, p(d), p(d),
                                        ctypes.c_int, d, p(d)]),
    }
    for name, (restype, argtypes) in sig.items():
        fn = getattr(lib, name)
        fn.restype = restype
        fn.argtypes = argtypes
