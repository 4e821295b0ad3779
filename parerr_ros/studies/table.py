"""The results table: one row per design, streamed to disk as results arrive.

Each finished batch is written at once as its own Parquet file in ``DIR/results.parts/``
(written to a temporary name, then renamed, so a killed run never leaves a torn file).
:meth:`ResultsTable.consolidate` merges everything into ``DIR/results.parquet``. A rerun
reads both, so every finished design survives Ctrl-C, a crash or a kill.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from .scoring import CERTIFIED_BOOL, CERTIFIED_FLOATS, count_names, metric_names

RESULTS = "results.parquet"
PARTS = "results.parts"
#: Part files kept before they are merged into ``results.parquet`` during a run (or a quarter
#: of the rows, whichever is more, so merging stays linear in the study size).
MAX_PARTS = 256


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
        self.study_hash = study_hash
        self.rows: dict[str, dict] = {}
        self._part = 0
        self.folder.mkdir(parents=True, exist_ok=True)
        (self.folder / PARTS).mkdir(exist_ok=True)
        self._load()

    @property
    def path(self) -> Path:
        return self.folder / RESULTS

    def _files(self) -> list[Path]:
        parts = sorted((self.folder / PARTS).glob("part-*.parquet"))
        return ([self.path] if self.path.is_file() else []) + parts

    def _load(self) -> None:
        for path in self._files():
            for row in pq.read_table(path).to_pylist():
                if row.get("study_hash") != self.study_hash:
                    raise TableMismatchError(
                        f"{path} holds results of another study (hash {row.get('study_hash')}, "
                        f"this study {self.study_hash}): use another --out folder"
                    )
                self.rows[row["design_id"]] = row
        numbers = [int(p.stem.split("-")[1]) for p in (self.folder / PARTS).glob("part-*.parquet")]
        self._part = max(numbers, default=-1) + 1

    def __contains__(self, design_id: str) -> bool:
        return design_id in self.rows

    def __len__(self) -> int:
        return len(self.rows)

    def append(self, rows: list[dict]) -> None:
        """Add rows and write them to a new part file now."""
        if not rows:
            return
        complete = [self._complete(row) for row in rows]
        table = pa.Table.from_pylist(complete, schema=self.schema)
        final = self.folder / PARTS / f"part-{self._part:06d}.parquet"
        temporary = final.with_suffix(".tmp")
        pq.write_table(table, temporary)
        os.replace(temporary, final)
        self._part += 1
        for row in complete:
            self.rows[row["design_id"]] = row
        if self._part >= max(MAX_PARTS, len(self.rows) // 4):
            self.consolidate()

    def _complete(self, row: dict) -> dict:
        """Every schema column present (NaN / 0 / "" for what a failed design lacks)."""
        full = {}
        for column in self.schema:
            value = row.get(column.name)
            if value is None:
                if pa.types.is_floating(column.type):
                    value = math.nan
                elif pa.types.is_integer(column.type):
                    value = 0
                elif pa.types.is_boolean(column.type):
                    value = False
                else:
                    value = ""
            full[column.name] = value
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
        ordered = sorted(self.rows.values(), key=lambda row: row["design_id"])
        table = pa.Table.from_pylist(ordered, schema=self.schema)
        temporary = self.path.with_suffix(".tmp")
        pq.write_table(table, temporary)
        os.replace(temporary, self.path)
        for part in (self.folder / PARTS).glob("part-*.parquet"):
            part.unlink()
        self._part = 0
        return self.path
