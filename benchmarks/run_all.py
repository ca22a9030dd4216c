"""Rerun the speed and accuracy benchmarks (`make bench`): the simulator
benchmark, the accuracy against the oracle (about 4 min), the bode and start-up
benchmarks, in one run; each writes its table under benchmarks/results/. The
blind diagnosis benchmark is longer (about 2-3 min a case):
`python benchmarks/blind/generate.py && python benchmarks/blind/score.py`."""
import runpy
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

SCRIPTS = ("simulator_benchmark.py", "accuracy_benchmark.py", "bode_benchmark.py", "startup_benchmark.py")

for script in SCRIPTS:
    print(f"\n===== {script} =====", flush=True)
    sys.argv = [script]
    runpy.run_path(str(HERE / script), run_name="__main__")
