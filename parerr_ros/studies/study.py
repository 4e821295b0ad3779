"""One study run: search on a Dask client, then results table, best design, Pareto picture and
summary in the output folder. Used by ``parerr study`` and directly by tests."""

from __future__ import annotations

import importlib
import json
import math
import threading
import time
from collections.abc import Callable
from pathlib import Path

from .params import base_values, design_id
from .pareto import front_rows, save_pareto_png
from .report import best_row, row_summary, write_best_yaml
from .runner import Progress, StudyRunner
from .search import run_search
from .table import ResultsTable

#: Modules a study run imports after its search has started: scipy's optimizer and
#: quasi-random engines (first needed by the search), then matplotlib's figure and PNG
#: writer (at the end). About 1.6 s and 1 s of imports on this project's machine.
RUN_IMPORTS = (
    "scipy.optimize",
    "scipy.stats.qmc",
    "matplotlib.figure",
    "matplotlib.backends.backend_agg",
)
_importer: threading.Thread | None = None


def import_in_background() -> threading.Thread:
    """Import :data:`RUN_IMPORTS` on a daemon thread, once per process, so that a study pays
    for them while its cluster starts and its workers load their kernels, rather than with
    idle workers (a search's first import) or at the end (the picture's). A module the run
    reaches first is then imported by the run itself; the import lock keeps that safe."""
    global _importer
    if _importer is None:

        def imports() -> None:
            for name in RUN_IMPORTS:
                importlib.import_module(name)

        _importer = threading.Thread(target=imports, name="parerr-study-imports", daemon=True)
        _importer.start()
    return _importer


def run_study(
    spec,
    out: Path,
    client,
    progress: Progress | None = None,
    on_rows: Callable[[list[dict]], None] | None = None,
) -> dict:
    """Run a study and write ``out/results.parquet``, ``best.yaml``, ``pareto.png``,
    ``summary.json``. Designs already in ``out``'s table are not evaluated again.

    Args:
        spec: a :class:`~.spec.StudySpec`; out: output folder; client: ``distributed.Client``.
        progress: progress line (None: none); on_rows: called with each finished batch.
    Returns:
        The summary mapping (also written to ``summary.json``); ``interrupted`` is True when
        Ctrl-C stopped the search, in which case the outputs cover the finished designs.
    Raises:
        table.TableMismatchError: ``out`` holds results of a different study.
    """
    out = Path(out)
    started = time.perf_counter()
    import_in_background()  # the search's and the picture's imports overlap the run
    study_hash = spec.study_hash()
    table = ResultsTable(
        out, spec.labels, len(spec.orientations), study_hash, certified=spec.certified
    )
    runner = StudyRunner(spec, table, client, progress=progress, on_rows=on_rows)
    table.update_feasibility(runner.judge)
    interrupted = False
    info: dict = {"strategy": spec.search.strategy}
    try:
        info = run_search(spec, runner.evaluate)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if progress:
            progress.close()
        table.consolidate()
    seconds = time.perf_counter() - started
    rows = list(table.rows.values())
    best = best_row(rows, spec.objective)
    for stale in (out / "best.yaml", out / "pareto.png"):
        stale.unlink(missing_ok=True)
    if best is not None:
        write_best_yaml(spec, best, out / "best.yaml")
    base_id = design_id(study_hash, {k: float(f"{v:.12g}") for k, v in base_values(spec).items()})
    base = table.rows.get(base_id)
    if any(row["status"] == "ok" for row in rows):
        save_pareto_png(
            rows,
            out / "pareto.png",
            f"{spec.name}: {len(rows)} designs",
            best and best["design_id"],
            base_id,
        )
    summary = {
        "study": spec.name,
        "spec": spec.source,
        "objective": spec.objective,
        "n_designs": len(rows),
        "n_feasible": sum(1 for row in rows if row["feasible"]),
        "n_failed": sum(1 for row in rows if row["status"] != "ok"),
        "n_evaluated": runner.evaluated,
        "n_skipped": runner.skipped,
        "best": row_summary(spec, best),
        "base": row_summary(spec, base),
        "pareto": [row_summary(spec, row) for row in front_rows(rows)],
        "seconds": seconds,
        "designs_per_second": runner.evaluated / seconds if seconds > 0 else math.nan,
        "search": info,
        "interrupted": interrupted,
        "files": {
            name: str(out / name)
            for name in ("results.parquet", "best.yaml", "pareto.png", "summary.json")
            if name == "summary.json" or (out / name).exists()
        },
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=_json) + "\n")
    return summary


def _json(value):
    """NaN-free JSON for numpy scalars."""
    number = float(value)
    return number if math.isfinite(number) else None
