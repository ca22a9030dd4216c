"""The discovered-model file: what `valve2d simulate --discovered FILE` replays
(docs/physics.md 12.7).

    {"format": "valve2d discovered model 1", "label": "discovered",
     "base": {"params": {...}, "effects": [{"effect": ..., "params": {...}}], "controller_mode": "pwm"},
     "terms": [{"port": "spool_torque", "kind": "linear", "variable": "x",
                "coefficient": -24.7, "interval95": {...}, "words": "..."}, ...]}

`base` is the model the terms were discovered on (non-default parameters and
vocabulary effects); `terms` are the discovered terms, each with its kind's
inner parameters by name (scale, width, rate and phase, corner_hz).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from ..effects import effects_from_list
from ..errors import Valve2dError
from ..io import write_json
from ..parameters import parse_assignment
from .terms import Term

FORMAT = "valve2d discovered model 1"


@dataclass(frozen=True)
class DiscoveredModel:
    terms: tuple
    params: dict
    effects: tuple
    controller_mode: str = "pwm"


def load(path) -> DiscoveredModel:
    """Read and check a model file; every mistake is one line naming the file and the field."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise Valve2dError(f"{path}: cannot read the discovered model ({exc.strerror})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise Valve2dError(f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
    if not isinstance(data, dict):
        raise Valve2dError(f"{path}: a discovered model is a JSON object")
    if data.get("format") != FORMAT:
        raise Valve2dError(f"{path}: 'format' must be '{FORMAT}' (got {data.get('format')!r})")
    if data.get("label") != "discovered":
        raise Valve2dError(f"{path}: 'label' must be 'discovered' (got {data.get('label')!r})")
    raw = data.get("terms")
    if not isinstance(raw, list) or not raw:
        raise Valve2dError(f"{path}: 'terms' must be a non-empty list")
    terms = []
    for n, item in enumerate(raw, 1):
        try:
            term = Term.from_dict({k: v for k, v in item.items() if k not in ("phase_note",)}
                                  if isinstance(item, dict) else item, where=f"term {n}")
        except Valve2dError as exc:
            raise Valve2dError(f"{path}: {exc}") from None
        terms.append(term)
    base = data.get("base", {})
    if not isinstance(base, dict):
        raise Valve2dError(f"{path}: 'base' must be an object")
    params = base.get("params", {})
    if not isinstance(params, dict):
        raise Valve2dError(f"{path}: 'base.params' must be an object of parameter names")
    try:
        effects = effects_from_list(base.get("effects", []))
    except Valve2dError as exc:
        raise Valve2dError(f"{path}: base effects: {exc}") from None
    mode = base.get("controller_mode", "pwm")
    if mode not in ("pwm", "smooth"):
        raise Valve2dError(f"{path}: 'base.controller_mode' must be pwm or smooth (got {mode!r})")
    return DiscoveredModel(tuple(terms), dict(params), effects, mode)


def save(model: dict, path) -> Path:
    """Write the model file atomically (sim/io.py: an interrupted write leaves the old file intact)."""
    return write_json(path, model)


def apply_to(path, params, effects, assignments=()) -> tuple:
    """(params, effects, terms) of a simulation that replays the model file on top of a
    command line's valve: the file's base parameters override the parameter set, the
    command line's --set assignments override those; the file's base effects join the
    command line's (an effect in both is an error)."""
    model = load(path)
    if model.params:
        try:
            params = params.replace(**model.params)
        except Valve2dError as exc:
            raise Valve2dError(f"{path}: base params: {exc}") from None
        overrides = dict(parse_assignment(a) for a in assignments)
        if overrides:
            params = params.replace(**overrides)
    names = {e.name for e in effects}
    both = sorted(names & {e.name for e in model.effects})
    if both:
        raise Valve2dError(f"{path}: effect '{both[0]}' is in the discovered model's base and on the command line")
    return params, tuple(effects) + tuple(model.effects), model.terms
