"""Where missing physics can enter, and which port the residual points to
(docs/physics.md 12.1).

Each port reaches only some (signal, experiment) pairs: on a `valve`
experiment the spool rotation is imposed, so a torque on the rotor or the
spool, or in the coupling, cannot show there at all; a slide force or a
chamber flow shows in x on both experiments and never in theta; a sensor
port shows in its own signal only (the theta sensor also in x on the valve
rig, where the recorded theta is the imposed input). A port is ranked by the
share of the residual's excess energy (per block excess NRMSE^2, each
recording counting alike) that lies within its reach.
"""
from __future__ import annotations

MECHANICAL = {("theta", "digital"), ("x", "digital")}
HYDRAULIC = {("x", "digital"), ("x", "valve")}
REACH = {
    "rotor_torque": MECHANICAL,
    "spool_torque": MECHANICAL,
    "coupling_torque": MECHANICAL,
    "slide_force": HYDRAULIC,
    "chamber_flow": HYDRAULIC,
    "sensor_theta": {("theta", "digital"), ("x", "valve")},
    "sensor_x": HYDRAULIC,
}
PORT_ORDER = tuple(REACH)
MIN_REACH = 0.25          # a port reaching less of the residual than this is not searched


def residual_energy(ev, targets, indices=None) -> dict:
    """Excess energy of the residual per (signal, experiment), shares summing to 1."""
    acc = {}
    for (i, sig), b in ev.blocks.items():
        if indices is not None and i not in indices:
            continue
        key = (sig, targets[i].info.experiment)
        acc[key] = acc.get(key, 0.0) + b.excess.excess_nrmse ** 2
    tot = sum(acc.values())
    return {k: v / tot for k, v in acc.items()} if tot > 0 else {}


def rank_ports(energy: dict) -> list[dict]:
    """[{port, reach, score, why}], best first (ties: the order of PORT_ORDER).

    A port's score is its reach, and for a port acting on the rotation also the
    balance of theta and x on the digital recordings: x follows theta through the
    servo screw, so a torque that changes one changes the other by a comparable
    share; a residual in x alone (or theta alone) does not come from the rotation."""
    theta, x = energy.get(("theta", "digital"), 0.0), energy.get(("x", "digital"), 0.0)
    balance = min(1.0, 3.0 * min(theta, x) / (theta + x)) if theta + x > 0 else 0.0
    out = []
    for port in PORT_ORDER:
        reach = sum(v for k, v in energy.items() if k in REACH[port])
        score = reach * (balance if REACH[port] is MECHANICAL else 1.0)
        why = _why(port, energy, reach)
        if REACH[port] is MECHANICAL and balance < 1.0:
            why += (f"; theta and x on digital recordings carry {100 * theta / max(theta + x, 1e-300):.0f} % / "
                    f"{100 * x / max(theta + x, 1e-300):.0f} % of it, where a torque on the rotation moves both alike")
        out.append({"port": port, "reach": round(reach, 3), "score": round(score, 3), "why": why})
    out.sort(key=lambda d: -d["score"])
    return out


def _where(energy: dict) -> str:
    parts = [f"{sig} on {exp} recordings {100 * v:.0f} %" for (sig, exp), v in
             sorted(energy.items(), key=lambda kv: -kv[1]) if v >= 0.005]
    return ", ".join(parts)


def _why(port, energy, reach) -> str:
    missed = {k: v for k, v in energy.items() if k not in REACH[port] and v >= 0.01}
    if not missed:
        return f"can produce all of the residual ({_where(energy)})"
    return (f"reaches {100 * reach:.0f} % of the residual; cannot act on " +
            ", ".join(f"{sig} on {exp} recordings ({100 * v:.0f} %)" for (sig, exp), v in missed.items()))
