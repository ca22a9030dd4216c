"""Reporting: figures, tables, CSV and Markdown of the analyses' results.

The analyses (`sim/frequency.py`, `sim/step_loss.py`, `sim/audit.py`) compute and
return dataclasses; the modules here turn them into files, always through
`sim/io.py` (atomic writes). Nothing here simulates.

    plots       matplotlib, headless (`pyplot`), figures saved atomically
    tables      numbers as text (`pct`, `fmt`, Markdown cells) and table CSVs
    bode        valve2d bode: bode.csv, bode.png, bandwidth.png, the bandwidth table
    steploss    valve2d steploss: steploss.csv, steploss.png, the summary table
    audit       valve2d audit: audit.md, audit.json and its figures
    traces      the demo's traces.png
"""
__all__: list[str] = []
