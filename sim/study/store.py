"""The output folder of a study: manifest, parts, results (see sim/study/runner.py).

    OUT/manifest.json              fingerprint, valves, chunk size, the study file's text
    OUT/parts/part-NNNNN.parquet   one per finished chunk
    OUT/results.parquet|.csv       every part joined in valve order, once all are there

Every file is written under a temporary name beside it and renamed into place
(atomic on POSIX), so a killed run leaves only whole files.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
from pathlib import Path

from ..errors import Valve2dError
from .characterise import output_columns
from .spec import Study
from .valves import ValveSet

MANIFEST = "manifest.json"
PARTS = "parts"


def chunks(n_valves: int, chunk_size: int) -> list[range]:
    """Consecutive valve indices, `chunk_size` to a chunk."""
    return [range(s, min(s + chunk_size, n_valves)) for s in range(0, n_valves, chunk_size)]


def fingerprint(study: Study, vs: ValveSet) -> str:
    from valve2d import __version__

    doc = {
        "valve2d": __version__,
        "characterisation": dataclasses.asdict(study.characterisation),
        "valves": [[v.index, v.label, v.grid_point, v.params.to_dict(), [e.to_dict() for e in v.effects],
                    v.recordings] for v in vs.valves],
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


def atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise Valve2dError(f"{path}: cannot write ({exc.strerror})") from None


class Store:
    """The output folder of a study: manifest, parts, results."""

    def __init__(self, out: Path, fp: str, n_valves: int, chunk_size: int, study: Study, restart: bool):
        self.out = Path(out)
        self.parts = self.out / PARTS
        try:
            self.parts.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise Valve2dError(f"{self.out}: cannot create the output folder ({exc.strerror})") from None
        manifest = self.out / MANIFEST
        self.resumed = False
        if manifest.exists():
            try:
                old = json.loads(manifest.read_text())
            except (OSError, ValueError):
                old = {}
            same = old.get("fingerprint") == fp and old.get("valves") == n_valves
            if not same and not restart:
                raise Valve2dError(
                    f"{self.out}: holds the results of another study (or of this one before it changed: "
                    f"{old.get('study_file', '?')}); give another --out, or --restart to discard them")
            if same and not restart:
                chunk_size = int(old["chunk_size"])
                self.resumed = True
            else:
                shutil.rmtree(self.parts)
                self.parts.mkdir()
                for name in ("results.parquet", "results.csv"):
                    (self.out / name).unlink(missing_ok=True)
        for stale in self.parts.glob(".*.tmp-*"):
            stale.unlink(missing_ok=True)        # a part being written when a run was killed
        self.chunk_size = chunk_size
        if not self.resumed:
            doc = {"fingerprint": fp, "valves": n_valves, "chunk_size": chunk_size,
                   "chunks": len(chunks(n_valves, chunk_size)), "study": study.name,
                   "study_file": str(study.path), "study_text": study.text}
            atomic_write_bytes(manifest, json.dumps(doc, indent=1).encode())

    def part_path(self, index: int) -> Path:
        return self.parts / f"part-{index:05d}.parquet"

    def done(self) -> set[int]:
        out = set()
        for p in self.parts.glob("part-*.parquet"):
            try:
                out.add(int(p.stem.split("-")[1]))
            except (IndexError, ValueError):
                continue
        return out

    def write_part(self, index: int, table) -> Path:
        import pyarrow as pa
        import pyarrow.parquet as pq

        sink = pa.BufferOutputStream()
        pq.write_table(table, sink)
        path = self.part_path(index)
        atomic_write_bytes(path, sink.getvalue().to_pybytes())
        return path

    def read_parts(self, n_chunks: int):
        import pyarrow as pa
        import pyarrow.parquet as pq

        return pa.concat_tables([pq.read_table(self.part_path(i)) for i in range(n_chunks)])


# ---------------------------------------------------------------------------
# tables
# ---------------------------------------------------------------------------
def _schema(study: Study, vs: ValveSet):
    import pyarrow as pa

    kinds = {"float": pa.float64(), "int": pa.int64(), "str": pa.string()}
    fields = [pa.field("valve", pa.int64()), pa.field("label", pa.string())]
    if study.grid:
        fields.append(pa.field("grid_point", pa.int64()))
    for name in vs.inputs:
        fields.append(pa.field(name, pa.int64() if name in ("N_0", "Z") else pa.float64()))
    fields += [pa.field(c.name, kinds[c.kind]) for c in output_columns(study.characterisation)]
    return pa.schema(fields)


def part_table(study: Study, vs: ValveSet, result, rows: range):
    """The Parquet table of one chunk: the valves' ids and varied inputs, then `result.columns`."""
    import pyarrow as pa

    valves = [vs.valves[i] for i in rows]
    data = {"valve": [v.index for v in valves], "label": [v.label for v in valves]}
    if study.grid:
        data["grid_point"] = [v.grid_point for v in valves]
    for name in vs.inputs:
        data[name] = [getattr(v.params, name) for v in valves]
    data.update(result.columns)
    return pa.table(data, schema=_schema(study, vs))


def write_results(table, out: Path, fmt: str) -> Path:
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    path = out / f"results.{fmt}"
    sink = pa.BufferOutputStream()
    if fmt == "parquet":
        pq.write_table(table, sink)
    else:
        pacsv.write_csv(table, sink)
    atomic_write_bytes(path, sink.getvalue().to_pybytes())
    return path
