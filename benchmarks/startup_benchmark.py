"""Start-up benchmark (issue 10 item 4): how long a user waits before valve2d works.

1. `valve2d --help`: the console script, start to exit (goal: under 0.3 s).
2. The first step of `valve2d simulate`: `valve2d simulate --step 0.1 --duration 25e-6`
   (one integration step, nothing written): start to exit, so it includes every import,
   loading the plugin, compiling the model and the step itself (goal: under 1 s).
3. `valve2d simulate --help` and `valve2d effects`, for reference.

Each is run `--repeats` times as a fresh process; the median and the minimum wall
times are reported, with the heaviest imports of one run (`python -X importtime`).

    python benchmarks/startup_benchmark.py  [--repeats 15] [--quick]

Writes benchmarks/results/startup.md and prints it (`--quick`: 5 repeats, no file).
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
VALVE2D = str(Path(sys.executable).with_name("valve2d"))
GOALS_S = {"help": 0.3, "first_step": 1.0}
CASES = {
    "help": [VALVE2D, "--help"],
    "first_step": [VALVE2D, "simulate", "--step", "0.1", "--duration", "25e-6"],
    "simulate_help": [VALVE2D, "simulate", "--help"],
    "effects": [VALVE2D, "effects"],
}


def wall_times(cmd, repeats: int) -> list[float]:
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    subprocess.run(cmd, env=env, capture_output=True, check=True)     # warm the file cache
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(cmd, env=env, capture_output=True, check=True)
        out.append(time.perf_counter() - t0)
    return out


def heaviest_imports(args: list[str], n: int = 6) -> list[tuple[str, float]]:
    """The top-level imports that cost most (cumulative), from -X importtime."""
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    proc = subprocess.run([sys.executable, "-X", "importtime", "-m", "valve2d.sim.cli", *args], env=env,
                          capture_output=True, text=True)
    rows = []
    for line in proc.stderr.splitlines():
        if not line.startswith("import time:") or "|" not in line:
            continue
        _, cumulative, name = (s.strip() for s in line[len("import time:"):].split("|"))
        if cumulative.isdigit() and not name.startswith(" ") and "." not in name.strip():
            rows.append((name.strip(), int(cumulative) * 1e-6))
    return sorted(rows, key=lambda r: -r[1])[:n]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    repeats = 5 if args.quick else args.repeats
    lines = ["# Start-up", "", f"Fresh processes, {repeats} runs each after one warm-up (file cache warm); "
             "wall time from start to exit.", "",
             "| command | median [s] | min [s] | goal [s] |", "|---|---|---|---|"]
    for name, cmd in CASES.items():
        t = wall_times(cmd, repeats)
        goal = GOALS_S.get(name)
        lines.append(f"| `{' '.join(['valve2d', *cmd[1:]])}` | {statistics.median(t):.3f} | {min(t):.3f} | "
                     f"{goal if goal else '-'} |")
    for label, argv in (("valve2d --help", ["--help"]), ("first step of valve2d simulate", CASES["first_step"][1:])):
        imports = ", ".join(f"{m} {1e3 * s:.0f} ms" for m, s in heaviest_imports(argv))
        lines += ["", f"Heaviest imports of `{label}` (cumulative, -X importtime): {imports or 'none'}."]
    text = "\n".join(lines) + "\n"
    print(text)
    if not args.quick:
        (HERE / "results").mkdir(exist_ok=True)
        (HERE / "results" / "startup.md").write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
