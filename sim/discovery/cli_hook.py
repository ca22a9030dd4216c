"""What `valve2d diagnose` writes for the discovery stage (one call from diagnosis/cli.py).

The diagnosis report (diagnosis/report.py) renders the vocabulary's entries;
the discovered ones get their own section (report.py of this package),
appended, and the discovered model is written beside the report as
`<report>_discovered.json`, the file `valve2d simulate --discovered` replays.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

from .model_file import save
from .report import markdown


def write_discovery(outcome, report_path: Path, directory, write_report) -> list[Path]:
    res = outcome.result
    shown = dict(res)
    shown["explanation"] = [e for e in res.get("explanation", []) if not e.get("discovered")]
    shown["partial_explanation"] = [e for e in res.get("partial_explanation", []) if not e.get("discovered")]
    if not shown["partial_explanation"]:
        shown.pop("partial_explanation")
    written = write_report(dataclasses.replace(outcome, result=shown), report_path, directory)
    section = markdown(res)
    if section:
        with open(report_path, "a") as f:
            f.write("\n" + section + "\n")
    model = res.get("discovery", {}).get("model_file")
    if model is not None:
        written.append(save(model, report_path.with_name(f"{report_path.stem}_discovered.json")))
    return written
