"""The results table: one row per design, streamed to disk as results arrive.

Each finished batch is appended at once, as one record batch, to this run's Arrow IPC stream
``DIR/results.parts/part-NNNNNN.arrows`` and flushed to the operating system. A killed run can
leave only the last batch of its stream torn: reading stops there and keeps every batch before
it. :meth:`ResultsTable.consolidate` merges everything into ``DIR/results.parquet``. A rerun
reads both (and the Parquet parts of earlier versions), then starts a stream of its own, so
every finished design survives Ctrl-C, a crash or a kill.

A stream rather than a Parquet file per batch: appending a task's rows (6, conversion
included) took 0.2 ms against 1.9 ms for a Parquet part (footer, writer set-up, rename), in the
process that also runs the optimizer and, on a LocalCluster, the scheduler.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import pyarrow as pa
import pyarrow.ipc as ipc
import pyarrow.parquet as pq

from .scoring import CERTIFIED_BOOL, CERTIFIED_FLOATS, count_names, metric_names

RESULTS = "results.parquet"
PARTS = "results.parts"
#: Suffixes of the part files: this version's streams, and the Parquet parts of earlier ones.
STREAM_SUFFIX, PARQUET_SUFFIX = ".arrows", ".parquet"


class TableMismatchError(ValueError):
    """The output folder holds results of another study (different workspace, base, ...)."""


def schema(labels: list[str], orientation_count: int, certified: bool = False) -> pa.Schema:
    """Column types: ids and texts as strings, parameters and metrics float64 [SI]; with
    ``certified``, the certified bound's columns too."""
    fields = [
        pa.field("design_id", pa.string()),
        pa.field("study_hash", pa.string()),
        pa.field("status", pa.string()),
        pa.field("feasible", pa.bool_()),
        pa.field("reason", pa.string()),
    ]
    fields += [pa.field(label, pa.float64()) for label in labels]
    fields += [pa.field(name, pa.float64()) for name in metric_names(orientation_count)]
    fields += [pa.field(name, pa.int64()) for name in count_names()]
    if certified:
        fields += [pa.field(name, pa.float64()) for name in CERTIFIED_FLOATS]
        fields += [pa.field(CERTIFIED_BOOL, pa.bool_())]
    fields += [pa.field("seconds", pa.float64()), pa.field("worker", pa.string())]
    return pa.schema(fields)


class ResultsTable:
    """Rows by design id, backed by ``DIR/results.parquet`` plus ``DIR/results.parts/``.

    Args:
        folder: the study's output folder (created if needed).
        labels: parameter column names; orientation_count: orientations of the workspace.
        study_hash: :meth:`~.spec.StudySpec.study_hash`; rows of another hash are refused.
        certified: the study's objective is the certified bound (its columns are kept).
    """

    def __init__(
        self,
        folder: Path,
        labels: list[str],
        orientation_count: int,
        study_hash: str,
        certified: bool = False,
    ):
        self.folder = Path(folder)
        self.schema = schema(labels, orientation_count, certified)
        #: What a column holds when a row lacks it, in column order.
        self._defaults = {column.name: _default(column.type) for column in self.schema}
        self.study_hash = study_hash
        self.rows: dict[str, dict] = {}
        self._part = 0
        self._stream: ipc.RecordBatchStreamWriter | None = None
        self._stream_file = None
        self.folder.mkdir(parents=True, exist_ok=True)
        (self.folder / PARTS).mkdir(exist_ok=True)
        self._load()

    @property
    def path(self) -> Path:
        return self.folder / RESULTS

    def _parts(self) -> list[Path]:
        """Part files in the order they were written."""
        parts = (self.folder / PARTS).glob("part-*")
        return sorted(p for p in parts if p.suffix in (STREAM_SUFFIX, PARQUET_SUFFIX))

    def _load(self) -> None:
        parts = self._parts()
        for path in ([self.path] if self.path.is_file() else []) + parts:
            for row in read_rows(path):
                if row.get("study_hash") != self.study_hash:
                    raise TableMismatchError(
                        f"{path} holds results of another study (hash {row.get('study_hash')}, "
                        f"this study {self.study_hash}): use another --out folder"
                    )
                self.rows[row["design_id"]] = row
        numbers = [int(p.stem.split("-")[1]) for p in parts]
        self._part = max(numbers, default=-1) + 1

    def __contains__(self, design_id: str) -> bool:
        return design_id in self.rows

    def __len__(self) -> int:
        return len(self.rows)

    def append(self, rows: list[dict]) -> None:
        """Add rows and append them to this run's stream now (flushed to the OS)."""
        if not rows:
            return
        complete = [self._complete(row) for row in rows]
        batch = pa.RecordBatch.from_pylist(complete, schema=self.schema)
        if self._stream is None:
            path = self.folder / PARTS / f"part-{self._part:06d}{STREAM_SUFFIX}"
            # "x": never append to a stream another run (killed, maybe torn) left behind.
            self._stream_file = open(path, "xb")  # noqa: SIM115 - closed by consolidate
            self._stream = ipc.new_stream(self._stream_file, self.schema)
            self._part += 1
        self._stream.write_batch(batch)
        self._stream_file.flush()
        for row in complete:
            self.rows[row["design_id"]] = row

    def _complete(self, row: dict) -> dict:
        """Every schema column present (NaN / 0 / "" for what a failed design lacks)."""
        full = {name: row.get(name) for name in self._defaults}
        for name in [name for name, value in full.items() if value is None]:
            full[name] = self._defaults[name]
        full["study_hash"] = self.study_hash
        return full

    def update_feasibility(self, judge) -> None:
        """Recompute ``feasible`` and ``reason`` of every ok row with ``judge(row)``."""
        for row in self.rows.values():
            if row["status"] == "ok":
                row["feasible"], row["reason"] = judge(row)

    def consolidate(self) -> Path:
        """Write all rows to ``results.parquet`` (atomically) and remove the part files.

        A crash between the two steps leaves parts that duplicate rows of the merged file;
        loading keeps one row per design id, so that is harmless.
        """
        self._close_stream()
        ordered = sorted(self.rows.values(), key=lambda row: row["design_id"])
        table = pa.Table.from_pylist(ordered, schema=self.schema)
        temporary = self.path.with_suffix(".tmp")
        pq.write_table(table, temporary)
        os.replace(temporary, self.path)
        for part in self._parts():
            part.unlink()
        self._part = 0
        return self.path

    def _close_stream(self) -> None:
        if self._stream is not None:
            self._stream.close()
            self._stream_file.close()
            self._stream = self._stream_file = None


def _default(column_type: pa.DataType):
    if pa.types.is_floating(column_type):
        return math.nan
    if pa.types.is_integer(column_type):
        return 0
    if pa.types.is_boolean(column_type):
        return False
    return ""


def read_rows(path: Path) -> list[dict]:
    """Rows of a Parquet file, or of a stream up to its first torn batch (a killed writer's
    last one): every complete batch before it is kept."""
    if path.suffix != STREAM_SUFFIX:
        return pq.read_table(path).to_pylist()
    rows: list[dict] = []
    with open(path, "rb") as file:
        try:
            reader = ipc.open_stream(file)
        except (pa.ArrowInvalid, OSError):  # killed before the schema was written
            return rows
        while True:
            try:
                batch = reader.read_next_batch()
            except (StopIteration, pa.ArrowInvalid, OSError):  # the end, or a torn batch
                break
            rows.extend(batch.to_pylist())
    return rows
