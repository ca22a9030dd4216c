"""Running a study in chunks, locally or on Ray, resumable.

The valves (all drawn up front, `valves.valve_set`) are cut into chunks of
`chunk_size` consecutive valves. Each finished chunk is written at once as one
Parquet part, `OUT/parts/part-NNNNN.parquet`, by writing a temporary file and
renaming it (atomic on POSIX): a part is either complete or absent. The
manifest `OUT/manifest.json`, written before the first part, holds the study's
fingerprint (a hash of every valve's parameters and effects, what is
characterised and valve2d's version) and the chunk size. A rerun with the same
study finds the manifest, skips the chunks whose part exists and runs the rest;
a different study in the same folder is refused (or, with `restart`, its parts
are removed first). When every part is there the parts are joined, in valve
order, into `OUT/results.parquet` (or `.csv`), with the summary beside it.

Engines:

* `local` (default): the chunks one after the other in this process, each
  chunk's dwells batched on MuJoCo's rollout threads (`workers` threads, default
  all cores). Nothing to start.
* `ray`: `ray.init()` starts a new local Ray cluster (or joins `address`; in a
  Python session where Ray is already initialised, that cluster is used); one actor
  per CPU of the cluster (or `workers`) imports valve2d, compiles the MJCF and
  loads the plugin once, and then runs chunk after chunk (single-threaded
  rollouts: Ray provides the parallelism) until the study is done; the driver
  writes each part as its result arrives. On a remote cluster every node needs
  valve2d installed (the same version) and, for a diagnosis, the recordings at
  the same path.

A chunk's results depend only on its valves, so both engines write identical
parts.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import Valve2dError
from .characterise import characterise_valves, check_valves
from .spec import Study
from .store import Store, chunks, fingerprint, part_table, write_results
from .valves import valve_set

ENGINES = ("local", "ray")


# ---------------------------------------------------------------------------
# one chunk (the unit of work of every engine)
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class ChunkResult:
    index: int
    columns: dict              # output column -> list (one entry per valve)
    cpu_s: float               # CPU time of the process (all its threads) for the chunk
    wall_s: float


def run_chunk(characterisation, index: int, valves, nthread: int | None = None) -> ChunkResult:
    wall, cpu = time.perf_counter(), time.process_time()
    cols = characterise_valves(characterisation, valves, nthread)
    return ChunkResult(index, cols, time.process_time() - cpu, time.perf_counter() - wall)


# ---------------------------------------------------------------------------
# engines
# ---------------------------------------------------------------------------
@dataclass
class StudyRun:
    """What a run did: where it wrote, which chunks it ran, and their timings."""

    out: Path
    results: Path | None
    chunks: int
    skipped: int
    engine: str
    chunk_size: int = 0
    # per chunk run: index, valves, cpu_s and wall_s (of the worker), latency_s (from the driver's
    # submitting it to its result, = wall_s locally), write_s (the driver writing the part),
    # driver_s (the driver's serial work for it: fetching the result, the next submit, the write)
    timings: list = field(default_factory=list)
    setup_s: float = 0.0                          # engine start-up (ray.init, actors)
    compute_s: float = 0.0                        # wall time from the first chunk to the last
    summary: object = None


def _progress(enabled: bool, total: int, initial: int):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc="sweep", unit="valve", disable=not enabled,
                file=sys.stderr, leave=False)


def _run_local(study, vs, store, pending, workers, bar, run):
    for index, rows in pending:
        res = run_chunk(study.characterisation, index, [vs.valves[i] for i in rows], workers)
        t_write = time.perf_counter()
        store.write_part(index, part_table(study, vs, res, rows))
        write_s = time.perf_counter() - t_write
        run.timings.append({"index": index, "valves": len(rows), "cpu_s": res.cpu_s, "wall_s": res.wall_s,
                            "latency_s": res.wall_s, "write_s": write_s, "driver_s": write_s})
        bar.update(len(rows))


def warm_up() -> None:
    """Import what a chunk needs (python-control for the theory's start, ...), compile
    the MJCF and load the plugin, so that the first chunk does not pay for them."""
    from ..model import build_model
    from ..parameters import PAPER
    from .bandwidth import start_frequency

    build_model(PAPER)
    start_frequency(PAPER, 1.0)


class _Worker:
    """A Ray actor: one process that keeps valve2d imported, the MJCF compiled and the
    plugin loaded between chunks (sim/model.py caches them per process)."""

    def __init__(self, characterisation):
        self.characterisation = characterisation
        warm_up()


    def ready(self) -> bool:
        return True

    def run(self, index, valves):
        return run_chunk(self.characterisation, index, valves, nthread=1)


def ray_module():
    try:
        import ray
    except ImportError:
        raise Valve2dError("--engine ray needs Ray: pip install 'valve2d[ray]'") from None
    return ray


def _run_ray(study, vs, store, pending, workers, address, bar, run):
    import logging

    ray = ray_module()
    t0 = time.perf_counter()
    started_here = not ray.is_initialized()
    if started_here:
        # "local" starts a new cluster even if RAY_ADDRESS or an earlier `ray start` names one
        kwargs = {"address": address or "local", "include_dashboard": False,
                  "logging_level": logging.WARNING, "log_to_driver": True}
        if workers and not address:
            kwargs["num_cpus"] = workers
        try:
            ray.init(**kwargs)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            where = f"the Ray cluster at {address}" if address else "a local Ray cluster"
            raise Valve2dError(f"--engine ray: cannot start or join {where} ({exc})") from None
    try:
        cpus = int(ray.cluster_resources().get("CPU", 1))
        n_actors = max(1, min(workers or cpus, cpus, len(pending)))
        Worker = ray.remote(num_cpus=1)(_Worker)
        actors = [Worker.remote(study.characterisation) for _ in range(n_actors)]
        try:
            ray.get([a.ready.remote() for a in actors])
        except ray.exceptions.RayError as exc:
            raise Valve2dError(f"--engine ray: valve2d cannot start on the cluster's workers (is the same "
                               f"valve2d installed on every node?): {str(exc).strip().splitlines()[-1]}") from None
        run.setup_s = time.perf_counter() - t0
        t_start = time.perf_counter()
        queue = list(pending)
        inflight = {}

        def submit(actor):
            index, rows = queue.pop(0)
            ref = actor.run.remote(index, [vs.valves[i] for i in rows])
            inflight[ref] = (actor, index, rows, time.perf_counter())

        for actor in actors:
            if queue:
                submit(actor)
        while inflight:
            ready, _ = ray.wait(list(inflight), num_returns=1)
            t_ready = time.perf_counter()
            ref = ready[0]
            actor, index, rows, t_sub = inflight.pop(ref)
            try:
                res = ray.get(ref)
            except ray.exceptions.RayTaskError as exc:
                cause = exc.as_instanceof_cause() if hasattr(exc, "as_instanceof_cause") else exc
                if isinstance(cause, Valve2dError):
                    raise Valve2dError(str(cause).splitlines()[-1]) from None
                raise
            except ray.exceptions.RayError as exc:     # a worker or its node died
                raise Valve2dError(f"--engine ray: the worker running chunk {index} was lost "
                                   f"({type(exc).__name__}); the {len(store.done())} parts written are kept: "
                                   f"run the same command again to resume") from None
            latency = time.perf_counter() - t_sub
            if queue:
                submit(actor)
            t_write = time.perf_counter()
            store.write_part(index, part_table(study, vs, res, rows))
            done_s = time.perf_counter()
            run.timings.append({"index": index, "valves": len(rows), "cpu_s": res.cpu_s, "wall_s": res.wall_s,
                                "latency_s": latency, "write_s": done_s - t_write, "driver_s": done_s - t_ready})
            bar.update(len(rows))
        run.compute_s = time.perf_counter() - t_start
    finally:
        if started_here:
            ray.shutdown()


# ---------------------------------------------------------------------------
# the whole study
# ---------------------------------------------------------------------------
def default_output_dir(study: Study) -> Path:
    return study.output_dir or Path(f"{study.path.stem}_results")


def run_study(study: Study, *, engine: str = "local", address: str | None = None, out=None,
              output_format: str | None = None, workers: int | None = None, chunk_size: int | None = None,
              restart: bool = False, progress: bool = True, summary: bool = True) -> StudyRun:
    """Run (or resume) a study and write its results; see the module docstring."""
    if engine not in ENGINES:
        raise Valve2dError(f"--engine {engine!r} is not known (known: {', '.join(ENGINES)})")
    if engine == "local" and address:
        raise Valve2dError("--address is for --engine ray")
    if workers is not None and workers < 1:
        raise Valve2dError(f"--workers {workers} must be at least 1")
    if chunk_size is not None and chunk_size < 1:
        raise Valve2dError(f"--chunk-size {chunk_size} must be at least 1")
    if engine == "ray":
        ray_module()
    fmt = output_format or study.output_format
    if fmt not in ("parquet", "csv"):
        raise Valve2dError(f"--format {fmt!r} is not known (known: parquet, csv)")
    vs = valve_set(study)
    check_valves(vs.valves, study.characterisation, study.path)
    out = Path(out) if out is not None else default_output_dir(study)
    store = Store(out, fingerprint(study, vs), len(vs), chunk_size or study.chunk_size, study, restart)
    all_chunks = list(enumerate(chunks(len(vs), store.chunk_size)))
    done = store.done()
    pending = [(i, rows) for i, rows in all_chunks if i not in done]
    run = StudyRun(out, None, len(all_chunks), len(all_chunks) - len(pending), engine,
                   chunk_size=store.chunk_size)
    if pending:
        initial = sum(len(rows) for i, rows in all_chunks if i in done)
        with _progress(progress, len(vs), initial) as bar:
            if engine == "local":
                t_setup = time.perf_counter()
                warm_up()
                run.setup_s = time.perf_counter() - t_setup
                t0 = time.perf_counter()
                _run_local(study, vs, store, pending, workers, bar, run)
                run.compute_s = time.perf_counter() - t0
            else:
                _run_ray(study, vs, store, pending, workers, address, bar, run)
    table = store.read_parts(len(all_chunks))
    run.results = write_results(table, out, fmt)
    if summary:
        from .summary import summarise

        run.summary = summarise(table, study, vs, out)
    return run
