"""Terms outside the vocabulary: ports, variables, kinds (docs/physics.md section 12).

A discovered term adds, at one **port** (a physical place where missing physics
enters the valve), the product of a coefficient and a **basis** of one valve
**variable**:

    output_port += c * basis_kind(u; p1, p2)

The registries below are the whole vocabulary of shapes; each kind carries its
equation, its inner parameters, its C code (valve_discrepancy.h) and its
shape name, so a new kind is one entry here plus one case in
`v2d_discrepancy_basis` (or, for a sensor-only kind, in sensor.py).
Plugin ports are evaluated in C every step (valve_discrepancy.c); the sensor
ports are the true-to-measured map of one signal and are applied to the
measured signal (sensor.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..errors import Valve2dError


@dataclass(frozen=True)
class Port:
    name: str
    code: int | None        # V2D_PORT_* of valve_discrepancy.h; None: a sensor port (Python)
    unit: str
    words: str              # "a torque on the spool rotation"
    signal: str | None = None   # the measured signal of a sensor port

    @property
    def in_plugin(self) -> bool:
        return self.code is not None


PORTS: dict[str, Port] = {p.name: p for p in [
    Port("rotor_torque", 0, "N m", "a torque on the rotor"),
    Port("spool_torque", 1, "N m", "a torque on the spool rotation"),
    Port("slide_force", 2, "N", "a force on the spool slide"),
    Port("chamber_flow", 3, "m^3/s", "a flow into the controlled chamber"),
    Port("coupling_torque", 4, "N m", "a torque in the rotor-spool coupling"),
    Port("sensor_theta", None, "rad", "an error of the theta sensor", "theta"),
    Port("sensor_x", None, "m", "an error of the x sensor", "x"),
]}


@dataclass(frozen=True)
class Variable:
    name: str
    code: int | None        # V2D_VAR_*; None: the measured signal itself (sensor ports)
    unit: str
    symbol: str
    words: str


VARIABLES: dict[str, Variable] = {v.name: v for v in [
    Variable("theta", 0, "rad", "theta", "the spool rotation"),
    Variable("theta_dot", 1, "rad/s", "theta'", "the spool's angular velocity"),
    Variable("rotor", 2, "rad", "theta_r", "the rotor angle"),
    Variable("rotor_dot", 3, "rad/s", "theta_r'", "the rotor's angular velocity"),
    Variable("twist", 4, "rad", "(theta_r - theta)", "the coupling's twist"),
    Variable("twist_dot", 5, "rad/s", "(theta_r' - theta')", "the coupling's twist rate"),
    Variable("x", 6, "m", "x", "the spool displacement"),
    Variable("x_dot", 7, "m/s", "x'", "the spool's axial velocity"),
    Variable("error", 8, "m", "e", "the servo error e = R tan(beta) theta - x"),
    Variable("opening_a", 9, "m", "h_A", "the opening of hole A"),
    Variable("opening_b", 10, "m", "h_B", "the opening of hole B"),
    Variable("pressure", 11, "Pa", "p_c", "the chamber pressure"),
    Variable("field_angle", 12, "rad", "theta_m", "the field angle"),
    Variable("electrical_angle", 13, "rad", "Z*theta_r", "the rotor's electrical angle"),
    Variable("load_angle", 14, "rad", "Z*(theta_m - theta_r)", "the stepper's load angle"),
    Variable("current_a", 15, "", "i_A", "the phase current A"),
    Variable("current_b", 16, "", "i_B", "the phase current B"),
    Variable("time", 17, "s", "t", "time"),
    Variable("measured", None, "", "y", "the measured signal"),
]}


def _sat(u, a):
    return np.clip(u, -a, a)


@dataclass(frozen=True)
class Kind:
    name: str
    code: int | None        # V2D_KIND_*; None: a sensor-only kind (dynamic, in sensor.py)
    inner: tuple            # names of the inner parameters p1, p2
    equation: str           # in u
    shape: str              # shape family reported (docs/physics.md 12.2)
    template: str           # the expression, {u} the variable's symbol, {p1} its inner parameter
    fn: object = None       # numpy basis (u, p1, p2) -> b, the law of v2d_discrepancy_basis

    def basis(self, u: np.ndarray, p1: float = 0.0, p2: float = 0.0) -> np.ndarray:
        """Static basis in numpy (the same law as v2d_discrepancy_basis)."""
        if self.fn is None:
            raise Valve2dError(f"kind '{self.name}' has no static basis (a sensor dynamic)")
        return self.fn(np.asarray(u, dtype=float), p1, p2)


KINDS: dict[str, Kind] = {k.name: k for k in [
    Kind("linear", 0, (), "u", "linear", "{u}", lambda u, a, b: u),
    Kind("abs", 1, (), "|u|", "abs", "|{u}|", lambda u, a, b: np.abs(u)),
    Kind("square", 2, (), "u^2", "square", "{u}^2", lambda u, a, b: u * u),
    Kind("signed_square", 3, (), "u*|u|", "signed_square", "{u}*|{u}|", lambda u, a, b: u * np.abs(u)),
    Kind("cube", 4, (), "u^3", "cubic", "{u}^3", lambda u, a, b: u**3),
    Kind("tanh", 5, ("scale",), "tanh(u/s)", "tanh", "tanh({u}/{p1})",
         lambda u, a, b: np.tanh(u / a) if a > 0 else np.sign(u)),
    Kind("deadzone", 6, ("width",), "u - clip(u, -a, a)", "dead_zone", "dz({u}, {p1})", lambda u, a, b: u - _sat(u, a)),
    Kind("saturation", 7, ("width",), "clip(u, -a, a)", "saturation", "clip({u}, +-{p1})", lambda u, a, b: _sat(u, a)),
    Kind("sine", 8, ("rate", "phase"), "sin(k*u + phi)", "periodic", "", lambda u, a, b: np.sin(a * u + b)),
    # sensor dynamics (the measured signal y as input; sensor.py)
    Kind("lowpass", None, ("corner_hz",), "lowpass_f(y) - y", "lowpass", "(lowpass_{p1} Hz({u}) - {u})"),
    Kind("play", None, ("width",), "play_b(y) - y", "play", "(play_{p1}({u}) - {u})"),
]}


@dataclass(frozen=True)
class Term:
    """One term: port, kind, variable, inner parameters p1 (scale, width, rate or
    corner frequency) and p2 (phase), coefficient (port unit per basis unit)."""

    port: str
    kind: str
    variable: str
    coefficient: float = 0.0
    p1: float = 0.0
    p2: float = 0.0

    def __post_init__(self):
        if self.port not in PORTS:
            raise Valve2dError(f"discovered term: unknown port '{self.port}' (known: {', '.join(PORTS)})")
        if self.kind not in KINDS:
            raise Valve2dError(f"discovered term: unknown kind '{self.kind}' (known: {', '.join(KINDS)})")
        if self.variable not in VARIABLES:
            raise Valve2dError(f"discovered term: unknown variable '{self.variable}' "
                               f"(known: {', '.join(VARIABLES)})")
        port, kind, var = PORTS[self.port], KINDS[self.kind], VARIABLES[self.variable]
        for name in ("coefficient", "p1", "p2"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise Valve2dError(f"discovered term {self.port}/{self.kind}: {name} = {v!r} is not a finite number")
        if port.in_plugin and (kind.code is None or var.code is None):
            raise Valve2dError(f"discovered term: kind '{self.kind}' of variable '{self.variable}' cannot act at "
                               f"the {self.port} port (sensor dynamics and the measured signal belong to a "
                               f"sensor port)")
        if not port.in_plugin and self.variable not in ("measured", "time"):
            raise Valve2dError(f"discovered term: a sensor port ({self.port}) takes the measured signal "
                               f"(variable 'measured') or time, not '{self.variable}'")
        if self.kind in ("tanh", "lowpass") and not self.p1 > 0:
            raise Valve2dError(f"discovered term {self.port}/{self.kind}: its {kind.inner[0]} p1 = {self.p1} "
                               f"must be positive")
        if self.kind in ("deadzone", "saturation", "play") and self.p1 < 0:
            raise Valve2dError(f"discovered term {self.port}/{self.kind}: its width p1 = {self.p1} must be >= 0")

    @property
    def in_plugin(self) -> bool:
        return PORTS[self.port].in_plugin

    @property
    def spec(self) -> Kind:
        return KINDS[self.kind]

    def row(self) -> tuple:
        """(port, kind, variable, p1, p2, coefficient): one row of the plugin's table."""
        return (float(PORTS[self.port].code), float(KINDS[self.kind].code), float(VARIABLES[self.variable].code),
                float(self.p1), float(self.p2), float(self.coefficient))

    def key(self) -> tuple:
        """The term's shape, without its coefficient (library bookkeeping)."""
        return (self.port, self.kind, self.variable, self.p1, self.p2)

    def with_values(self, **changes) -> Term:
        return replace(self, **changes)

    @property
    def shape(self) -> str:
        """Shape family for reports and scorers: the kind's shape, with `sine` told apart as
        `harmonic` (periodic in an angle) or `periodic` (in time), and a tanh whose scale is
        far below the variable's size reported as `sign` by words.py."""
        if self.kind == "sine":
            return "periodic" if self.variable == "time" else "harmonic"
        return KINDS[self.kind].shape

    def expression(self) -> str:
        """The basis in the valve's symbols, e.g. 'tanh(theta'/0.01)', 'sin(2*Z*theta_r + 0.3)'."""
        u = VARIABLES[self.variable].symbol
        if self.kind != "sine":
            return KINDS[self.kind].template.format(u=u, p1=f"{self.p1:.3g}" if self.kind != "lowpass"
                                                    else f"{self.p1:.4g}")
        if self.variable == "electrical_angle":
            arg = f"{self.p1:g}*Z*theta_r"
        elif self.variable == "time":
            arg = f"2*pi*{self.p1 / (2 * math.pi):.4g} Hz*t"
        else:
            arg = f"{self.p1:.4g}*{u}"
        if not self.p2:
            return f"sin({arg})"
        if abs(self.p2 - 0.5 * math.pi) < 1e-12:
            return f"cos({arg})"
        return f"sin({arg} {'-' if self.p2 < 0 else '+'} {abs(self.p2):.3g})"

    def to_dict(self) -> dict:
        kind = KINDS[self.kind]
        d = {"port": self.port, "kind": self.kind, "variable": self.variable, "coefficient": self.coefficient}
        for name, value in zip(kind.inner, (self.p1, self.p2)):
            d[name] = value
        return d

    @classmethod
    def from_dict(cls, d: dict, where: str = "discovered term") -> Term:
        if not isinstance(d, dict):
            raise Valve2dError(f"{where}: expected an object with port, kind, variable, coefficient")
        for key in ("port", "kind", "variable", "coefficient"):
            if key not in d:
                raise Valve2dError(f"{where}: missing '{key}'")
        kind = KINDS.get(d["kind"])
        if kind is None:
            raise Valve2dError(f"{where}: unknown kind '{d['kind']}' (known: {', '.join(KINDS)})")
        inner = []
        for name in kind.inner:
            if name not in d and not (name == "phase"):
                raise Valve2dError(f"{where}: kind '{kind.name}' needs '{name}'")
            inner.append(d.get(name, 0.0))
        allowed = {"port", "kind", "variable", "coefficient", *kind.inner}
        extra = sorted(set(d) - allowed - {"words", "interval95", "shape", "term", "label"})
        if extra:
            raise Valve2dError(f"{where}: unknown field '{extra[0]}'")
        values = []
        for name, v in [("coefficient", d["coefficient"])] + list(zip(kind.inner, inner)):
            try:
                values.append(float(v))
            except (TypeError, ValueError):
                raise Valve2dError(f"{where}: {name} = {v!r} is not a number") from None
        p = values[1:] + [0.0] * (2 - len(values[1:]))
        try:
            return cls(str(d["port"]), kind.name, str(d["variable"]), values[0], p[0], p[1])
        except Valve2dError as exc:
            raise Valve2dError(f"{where}: {str(exc).removeprefix('discovered term: ')}") from None


def native_basis(kind: str, u: float, p1: float = 0.0, p2: float = 0.0) -> tuple[float, float]:
    """(basis, d basis/du) of a plugin kind as the C plugin evaluates it
    (v2d_discrepancy_basis of valve_discrepancy.c), for tests and checks."""
    import ctypes

    from ..native import library

    fn = library().v2d_discrepancy_basis
    fn.restype = ctypes.c_double
    fn.argtypes = [ctypes.c_int, ctypes.c_double, ctypes.c_double, ctypes.c_double, ctypes.POINTER(ctypes.c_double)]
    slope = ctypes.c_double()
    value = fn(KINDS[kind].code, float(u), float(p1), float(p2), ctypes.byref(slope))
    return value, slope.value
