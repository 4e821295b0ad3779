"""Design studies (parerr_ros.studies): tiny studies on Dask, checked against direct calls."""

import copy
import dataclasses
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from parerr_ros.accuracy import (
    MethodUsed,
    Status,
    builtin_robots,
    design_from_mapping,
    load_design,
    local_max_errors,
)
from parerr_ros.accuracy.kinematics import inverse_kinematics
from parerr_ros.studies import StudyError, run_study, study_from_mapping
from parerr_ros.studies.params import apply_family, family_defaults
from parerr_ros.studies.pareto import pareto_front
from parerr_ros.studies.scoring import ScoringSettings
from parerr_ros.studies.table import read_rows
from parerr_ros.studies.tasks import score_batch

VENV_BIN = Path(sys.executable).parent
PHI10 = math.radians(10.0)
STEP = 0.04  # [m], coarse: about 60 nodes per orientation
#: Columns that differ between runs of the same design (timing, which worker ran it).
RUN_COLUMNS = {"seconds", "worker"}


def tiny_mapping(**search) -> dict:
    """A 2 x 3 grid study on the paper 3-PRR; link length -0.1 m is an invalid design."""
    return {
        "name": "tiny",
        "base": "paper-3prr",
        "workspace": {"orientations": [0.0, PHI10], "step": STEP},
        "joints": {"max_stroke": 0.76},
        "parameters": [
            {"family": "base_radius", "values": [0.30, 0.35]},
            {"path": "legs[*].link_length", "values": [0.40, 0.43, -0.1], "name": "link"},
        ],
        "search": {"strategy": "grid", **search},
        "batch_size": 2,
    }


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster

    cluster = LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0"
    )
    dask_client = Client(cluster)
    yield dask_client
    dask_client.close()
    cluster.close()


@pytest.fixture(scope="module")
def tiny_run(client, tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny")
    spec = study_from_mapping(tiny_mapping())
    summary = run_study(spec, out, client)
    return spec, out, summary


def table_rows(out: Path) -> dict[str, dict]:
    rows = pq.read_table(out / "results.parquet").to_pylist()
    return {
        row["design_id"]: {k: v for k, v in row.items() if k not in RUN_COLUMNS} for row in rows
    }


def same_rows(a: dict[str, dict], b: dict[str, dict]) -> bool:
    if a.keys() != b.keys():
        return False
    for key in a:
        for column, value in a[key].items():
            other = b[key][column]
            both_nan = isinstance(value, float) and math.isnan(value) and math.isnan(other)
            if not both_nan and value != other:
                return False
    return True


def independent_design(base_radius: float, link: float):
    """The paper 3-PRR with A_i scaled to base_radius and every link set, built by hand."""
    data = yaml.safe_load(builtin_robots()["paper-3prr"].read_text())
    for leg in data["legs"]:
        leg["base"] = [c * base_radius / 0.35 for c in leg["base"]]
        leg["link_length"] = link
        del leg["joint_limits"]
    return design_from_mapping(data)


def grid_poses(design) -> np.ndarray:
    lower, upper = design.workspace.bounds()
    xs = np.arange(math.ceil(lower[0] / STEP - 1e-9), math.floor(upper[0] / STEP + 1e-9) + 1)
    ys = np.arange(math.ceil(lower[1] / STEP - 1e-9), math.floor(upper[1] / STEP + 1e-9) + 1)
    gx, gy = np.meshgrid(xs * STEP, ys * STEP)
    points = np.stack([gx.ravel(), gy.ravel()], axis=1)
    points = points[design.workspace.contains(points)]
    return np.concatenate(
        [np.column_stack([points, np.full(len(points), phi)]) for phi in (0, PHI10)]
    )


@pytest.mark.slow
def test_tiny_study_matches_direct_computation(tiny_run):
    spec, out, summary = tiny_run
    rows = table_rows(out)
    assert len(rows) == 6 and summary["n_designs"] == 6
    scored = [row for row in rows.values() if row["status"] == "ok"]
    assert len(scored) == 4
    for row in scored:
        design = independent_design(row["base_radius"], row["link"])
        poses = grid_poses(design)
        result = local_max_errors(design, poses, "auto")
        ok = result.status == Status.OK
        assert row["n_nodes"] == len(poses) and row["n_ok"] == ok.sum()
        assert row["worst_position_error"] == pytest.approx(
            result.max_position_error[ok].max(), rel=1e-12
        )
        assert row["p95_position_error"] == pytest.approx(
            np.percentile(result.max_position_error[ok], 95), rel=1e-12
        )
        assert row["worst_orientation_error"] == pytest.approx(
            result.max_orientation_error[ok].max(), rel=1e-12
        )
        q = inverse_kinematics(design, poses)
        strokes = np.nanmax(q, axis=0) - np.nanmin(q, axis=0)
        for leg in range(3):
            assert row[f"stroke_{leg + 1}"] == pytest.approx(strokes[leg], rel=1e-12)
        assert row["stroke"] == pytest.approx(strokes.max(), rel=1e-12)
        fits = strokes.max() + 2e-5 <= 0.76
        assert row["feasible"] == (bool(ok.all()) and fits)


def test_failing_designs_recorded_and_study_completes(tiny_run):
    _, out, summary = tiny_run
    invalid = [row for row in table_rows(out).values() if row["status"] == "invalid"]
    assert len(invalid) == 2 and summary["n_failed"] == 2
    for row in invalid:
        assert row["link"] == -0.1 and not row["feasible"]
        assert "legs[0].link_length: must be positive" in row["reason"]
        assert math.isnan(row["worst_position_error"])


def test_a_design_whose_scoring_raises_is_failed_not_raised():
    data = yaml.safe_load(builtin_robots()["paper-3prr"].read_text())
    rows = score_batch([("x", {"a": 1.0}, data)], ScoringSettings((0.0,), STEP, "no-such-method"))
    assert rows[0]["status"] == "failed" and "ValueError" in rows[0]["reason"]


def test_outputs_best_yaml_loads_and_is_the_best_feasible(tiny_run):
    spec, out, summary = tiny_run
    assert set(summary) >= {"n_designs", "n_feasible", "best", "seconds", "designs_per_second"}
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["n_feasible"] == summary["n_feasible"]
    rows = table_rows(out).values()
    feasible = [row for row in rows if row["feasible"]]
    best = min(feasible, key=lambda row: row["worst_position_error"])
    assert summary["best"]["design_id"] == best["design_id"]
    assert summary["best"]["parameters"] == {
        "base_radius": best["base_radius"],
        "link": best["link"],
    }
    design = load_design(out / "best.yaml")
    result = local_max_errors(design, grid_poses(design), "auto")
    assert np.all(result.status == Status.OK)  # the placed joint window serves the workspace
    assert result.max_position_error.max() == pytest.approx(best["worst_position_error"], rel=1e-12)
    low, high = design.legs[0].joint_limits
    assert high - low == pytest.approx(0.76)
    assert (out / "pareto.png").stat().st_size > 1000


def test_a_failed_task_fails_its_designs_only(monkeypatch, tmp_path):
    """A task that raises (a lost worker, say) gives its designs failed rows naming the error;
    the call's other tasks are stored as usual."""
    from distributed import Client, LocalCluster

    from parerr_ros.studies import runner as runner_module
    from parerr_ros.studies.table import ResultsTable

    real = runner_module.score_candidates

    def flaky(batch, settings):
        if any(values["link"] == 0.43 for _, values in batch.items):
            raise RuntimeError("worker lost")
        return real(batch, settings)

    monkeypatch.setattr(runner_module, "score_candidates", flaky)
    spec = study_from_mapping(tiny_mapping())
    table = ResultsTable(tmp_path, spec.labels, len(spec.orientations), spec.study_hash())
    values = [{"base_radius": r, "link": link} for r in (0.30, 0.35) for link in (0.40, 0.43)]
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False) as cluster:
        with Client(cluster) as local:
            rows = runner_module.StudyRunner(spec, table, local).evaluate(values, batch_size=1)
    assert len(rows) == 4
    for row in rows:
        if row["link"] == 0.43:
            assert row["status"] == "failed" and not row["feasible"], row
            assert row["reason"] == "task failed: RuntimeError: worker lost"
        else:
            assert row["status"] == "ok", row
    assert len(table) == 4 and len(list((tmp_path / "results.parts").glob("*.arrows"))) == 1


def test_a_killed_writers_torn_stream_keeps_every_complete_batch(tmp_path):
    """The table's stream cut at every byte of its last batch (a run killed while writing):
    reading keeps every complete batch and drops the torn one; a resumed table writes a stream
    of its own beside it, and consolidating gives every row once."""
    from parerr_ros.studies.table import ResultsTable

    labels = ["a"]
    rows = [
        {"design_id": f"d{i:02d}", "status": "ok", "a": 0.1 * i, "worst_position_error": 1e-5 * i}
        for i in range(12)
    ]
    table = ResultsTable(tmp_path, labels, 1, "hash")
    for start in range(0, 12, 4):
        table.append(rows[start : start + 4])
    (stream,) = (tmp_path / "results.parts").glob("part-*.arrows")
    whole = stream.read_bytes()
    table.append(rows[:1])  # the same design again: one row per design id
    with_last = stream.read_bytes()
    assert len(read_rows(stream)) == 13
    for cut in range(len(whole), len(with_last)):
        stream.write_bytes(with_last[:cut])
        assert [row["design_id"] for row in read_rows(stream)] == [r["design_id"] for r in rows]
    stream.write_bytes(with_last[: len(whole) - 1])  # the third batch torn
    assert len(read_rows(stream)) == 8
    resumed = ResultsTable(tmp_path, labels, 1, "hash")
    assert sorted(resumed.rows) == [r["design_id"] for r in rows[:8]]
    resumed.append(rows[8:])
    assert len(list((tmp_path / "results.parts").glob("part-*.arrows"))) == 2
    merged = pq.read_table(resumed.consolidate()).to_pylist()
    assert [row["design_id"] for row in merged] == [r["design_id"] for r in rows]
    assert [row["a"] for row in merged] == [r["a"] for r in rows]
    assert not list((tmp_path / "results.parts").iterdir())


def test_interrupted_run_resumes_to_the_same_table(client, tiny_run, tmp_path):
    spec = study_from_mapping(tiny_mapping())
    calls = []

    def interrupt(rows):
        calls.append(rows)
        if len(calls) == 2:
            raise KeyboardInterrupt

    first = run_study(spec, tmp_path, client, on_rows=interrupt)
    assert first["interrupted"] and 0 < first["n_designs"] < 6
    done = first["n_designs"]
    assert len(pq.read_table(tmp_path / "results.parquet")) == done
    second = run_study(spec, tmp_path, client)
    assert not second["interrupted"]
    assert second["n_skipped"] == done and second["n_evaluated"] == 6 - done
    assert same_rows(table_rows(tmp_path), table_rows(tiny_run[1]))


def start(command: list[str], log: Path) -> subprocess.Popen:
    return subprocess.Popen(command, stdout=log.open("w"), stderr=subprocess.STDOUT)


@pytest.mark.process
def test_external_scheduler_and_worker_give_the_same_table(tiny_run, tmp_path):
    scheduler_file = tmp_path / "scheduler.json"
    processes = [
        start(
            [
                str(VENV_BIN / "dask"),
                "scheduler",
                "--port",
                "0",
                "--no-dashboard",
                "--host",
                "127.0.0.1",
                "--scheduler-file",
                str(scheduler_file),
            ],
            tmp_path / "scheduler.log",
        )
    ]
    try:
        deadline = time.monotonic() + 60
        while not scheduler_file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(scheduler_file.read_text())["address"]
        processes.append(
            start(
                [
                    str(VENV_BIN / "dask"),
                    "worker",
                    address,
                    "--nthreads",
                    "1",
                    "--nworkers",
                    "1",
                    "--no-dashboard",
                ],
                tmp_path / "worker.log",
            )
        )
        spec_path = tmp_path / "tiny.yaml"
        spec_path.write_text(yaml.safe_dump(tiny_mapping()))
        out = tmp_path / "out"
        done = subprocess.run(
            [
                str(VENV_BIN / "parerr"),
                "study",
                str(spec_path),
                "--out",
                str(out),
                "--scheduler",
                address,
                "--json",
            ],
            capture_output=True,
            text=True,
            timeout=300,
            env={**os.environ},
        )
        assert done.returncode == 0, done.stderr
        summary = json.loads(done.stdout)
        assert summary["n_designs"] == 6
        assert same_rows(table_rows(out), table_rows(tiny_run[1]))
        workers = {row["worker"] for row in pq.read_table(out / "results.parquet").to_pylist()}
        assert all(str(processes[0].pid) not in w for w in workers)
    finally:
        for process in reversed(processes):
            process.terminate()
        for process in processes:
            process.wait(timeout=30)


def test_optimizer_evaluates_through_the_table(client, tmp_path):
    mapping = tiny_mapping(strategy="optimize", maxiter=2, popsize=3, seed=0)
    mapping["parameters"] = [{"family": "link_length", "range": [0.38, 0.45]}]
    spec = study_from_mapping(mapping)
    summary = run_study(spec, tmp_path, client)
    optimizer = summary["search"]["optimizer"]
    rows = pq.read_table(tmp_path / "results.parquet").to_pylist()
    assert len(rows) == summary["n_designs"] >= 3
    feasible = [row for row in rows if row["feasible"]]
    assert optimizer["fun"] == pytest.approx(min(row["worst_position_error"] for row in feasible))


def test_family_parameters_regenerate_the_paper_legs():
    data = yaml.safe_load(builtin_robots()["paper-3prr"].read_text())
    values = family_defaults(data)
    assert values == pytest.approx(
        {
            "base_radius": 0.35,
            "platform_radius": 0.1,
            "platform_angle": 0.0,
            "guide_angle": 0.0,
            "link_length": 0.4,
        },
        abs=1e-12,
    )
    rebuilt = copy.deepcopy(data)
    apply_family(rebuilt, values)
    for leg, original in zip(rebuilt["legs"], data["legs"], strict=True):
        for key in ("base", "platform", "guide"):
            assert leg[key] == pytest.approx(original[key], abs=1e-12)


def test_pareto_front_matches_brute_force():
    rng = np.random.default_rng(3)
    position, orientation = rng.random(200), rng.random(200)
    position[5] = np.nan
    front = set(pareto_front(position, orientation).tolist())
    for i in range(200):
        if not np.isfinite(position[i]):
            assert i not in front
            continue
        dominated = np.any(
            (position <= position[i])
            & (orientation <= orientation[i])
            & ((position < position[i]) | (orientation < orientation[i]))
        )
        assert (i in front) == (not dominated)


def test_every_spec_error_is_named_with_its_field_path():
    bad = {
        "base": "paper-3prr",
        "workspace": {"step": -1, "region": {"type": "disk", "radius": "big"}},
        "joints": {"window": "sliding"},
        "parameters": [
            {"family": "base_radius", "range": [0.4, 0.3]},
            {"path": "legs[7].link_length", "values": [0.4]},
            {"family": "proximal_length", "values": [0.2]},
            {"family": "wheel_size", "values": [1]},
            {"path": "eps", "values": [1e-5, "x"]},
            {"path": "eps"},
            {"family": "platform_radius", "values": [0.1], "name": "stroke"},
        ],
        "objective": "happiness",
        "constraints": {"max": {"colour": 1}, "min_fraction_ok": 2},
        "search": {"strategy": "guess", "samples": 0},
        "batch_size": 0,
        "extra": 1,
    }
    with pytest.raises(StudyError) as caught:
        study_from_mapping(bad)
    paths = [path for path, _ in caught.value.problems]
    expected = [
        "workspace.step",
        "workspace.region.radius",
        "joints.window",
        "parameters[0].range",
        "parameters[1].path",
        "parameters[2].family",
        "parameters[3].family",
        "parameters[4].values[1]",
        "parameters[5]",
        "parameters[6].name",
        "objective",
        "constraints.max.colour",
        "constraints.min_fraction_ok",
        "search.strategy",
        "search.samples",
        "batch_size",
        "extra",
    ]
    for path in expected:
        assert path in paths, (path, caught.value.problems)
    with pytest.raises(StudyError) as caught:
        study_from_mapping({"base": "no-such-robot", "workspace": {"step": 0.01}, "parameters": []})
    assert {"base", "parameters"} <= {path for path, _ in caught.value.problems}


def test_cli_bad_spec_exits_2_naming_the_field(tmp_path):
    spec_path = tmp_path / "bad.yaml"
    mapping = tiny_mapping()
    mapping["parameters"][0]["range"] = [1, 0]
    del mapping["parameters"][0]["values"]
    spec_path.write_text(yaml.safe_dump(mapping))
    done = subprocess.run(
        [str(VENV_BIN / "parerr"), "study", str(spec_path), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2
    assert "parameters[0].range" in done.stderr and len(done.stderr.strip().splitlines()) == 1


@pytest.mark.process
def test_ctrl_c_keeps_finished_designs(tmp_path):
    """SIGINT to the whole process group, as Ctrl-C in a terminal: exit 130, rows kept."""
    import signal

    mapping = tiny_mapping()
    mapping["parameters"] = [{"family": "link_length", "range": [0.38, 0.5], "points": 400}]
    mapping["batch_size"] = 1
    spec_path = tmp_path / "many.yaml"
    spec_path.write_text(yaml.safe_dump(mapping))
    out = tmp_path / "out"
    process = subprocess.Popen(
        [str(VENV_BIN / "parerr"), "study", str(spec_path), "--out", str(out), "--workers", "1"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        deadline = time.monotonic() + 120
        parts = out / "results.parts"
        while time.monotonic() < deadline and process.poll() is None:
            # The run's stream, read while it is written (its last batch may be torn).
            if sum(len(read_rows(path)) for path in parts.glob("part-*.arrows")) >= 3:
                break
            time.sleep(0.1)
        os.killpg(process.pid, signal.SIGINT)
        stdout, stderr = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    assert process.returncode == 130, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] and 3 <= summary["n_designs"] < 401
    assert len(pq.read_table(out / "results.parquet")) == summary["n_designs"]
    assert "Traceback" not in stderr, stderr


@pytest.mark.parametrize("strategy", ["sobol", "lhs"])
def test_quasi_random_designs_cover_the_ranges(strategy):
    from parerr_ros.studies.search import qmc_value_sets

    mapping = tiny_mapping(strategy=strategy, samples=16, seed=2)
    mapping["parameters"][0] = {"family": "base_radius", "range": [0.3, 0.35]}
    sets = qmc_value_sets(study_from_mapping(mapping))
    assert len(sets) == 16
    radii = np.array([s["base_radius"] for s in sets])
    assert np.all((radii >= 0.3) & (radii <= 0.35)) and len(set(radii)) == 16
    # Stratified: each quarter of the range holds 4 of the 16 samples.
    assert np.bincount(((radii - 0.3) / 0.05 * 4).astype(int), minlength=4).tolist() == [4] * 4
    assert {s["link"] for s in sets} <= {0.40, 0.43, -0.1}


def test_fixed_window_keeps_the_joint_limits():
    from parerr_ros.studies.params import candidate_mapping
    from parerr_ros.studies.scoring import score_mapping

    mapping = tiny_mapping()
    mapping["joints"] = {"window": "fixed"}
    spec = study_from_mapping(mapping)
    candidate = candidate_mapping(spec, {"base_radius": 0.35, "link": 0.4})
    assert all(leg["joint_limits"] == [-0.4927, 0.2673] for leg in candidate["legs"])
    assert spec.constraints.max_stroke == (math.inf,) * 3
    row = score_mapping(candidate, ScoringSettings((PHI10,), 0.005, "corners"))
    # The paper's window: the 62 nodes its legs cannot reach, plus those its joints leave.
    assert row["n_unreachable"] >= 62


def rpr_spec(**extra):
    """paper-3rpr over its own disk at 0 and 10 deg: auto's edges hold its worst position
    error (method edges_refined at the worst node), so the corners-first shortcut must
    recompute it."""
    return study_from_mapping(
        {
            "name": "rpr",
            "base": "paper-3rpr",
            "workspace": {"step": 0.01},
            "parameters": [{"path": "eps", "values": [2.0e-4, 5.0e-4]}],
            "search": {"strategy": "grid"},
            **extra,
        }
    )


def direct_metrics(design, poses, orientations: int) -> dict:
    """The row's error metrics written from one auto pass over every node, by hand."""
    result = local_max_errors(design, poses, "auto", backend="compiled")
    ok = result.status == Status.OK
    per = len(poses) // orientations
    position = np.where(ok, result.max_position_error, -np.inf)
    orientation = np.where(ok, result.max_orientation_error, -np.inf)
    metrics = {
        "worst_position_error": position.max(),
        "worst_orientation_error": orientation.max(),
        "p95_position_error": np.percentile(result.max_position_error[ok], 95.0),
        "min_singularity_measure": np.nanmin(np.abs(result.min_type2_measure)),
        "n_ok": int(ok.sum()),
    }
    for k in range(orientations):
        metrics[f"worst_position_error_o{k}"] = position[k * per : (k + 1) * per].max()
        metrics[f"worst_orientation_error_o{k}"] = orientation[k * per : (k + 1) * per].max()
    edges = ok & (result.position_method >= MethodUsed.EDGES)
    return metrics, int(np.argmax(position)) in np.flatnonzero(edges)


@pytest.mark.parametrize("edge_excess", [None, 0.0])
def test_corners_first_scores_equal_auto_on_every_node(monkeypatch, edge_excess):
    """Every error metric of a row equals the one auto pass gives, to the last bit, where
    auto's edges hold the worst position error; also with no edge excess allowed (the
    design then falls back to auto on every node)."""
    from parerr_ros.accuracy import compiled_available
    from parerr_ros.studies import corners_first, scoring
    from parerr_ros.studies.params import candidate_mapping

    if not compiled_available():
        pytest.skip("the shortcut runs with the compiled kernel only")
    if edge_excess is not None:
        monkeypatch.setattr(corners_first, "EDGE_EXCESS", edge_excess)
    spec = rpr_spec()
    settings = ScoringSettings(spec.orientations, spec.step, spec.method)
    for eps in (2.0e-4, 5.0e-4):
        mapping = candidate_mapping(spec, {"eps": eps})
        row = scoring.score_mapping(mapping, settings)
        design = design_from_mapping(mapping)
        poses = scoring.required_poses(design, settings)
        expected, worst_on_edge = direct_metrics(design, poses, 2)
        assert worst_on_edge  # else this test could not fail
        for name, value in expected.items():
            assert row[name] == value, name


def test_decisive_nodes_are_few():
    """The shortcut analyses with auto only a small share of the nodes (it would be no
    faster otherwise); every order statistic's node is among them."""
    from parerr_ros.accuracy import compiled_available
    from parerr_ros.studies import corners_first, scoring
    from parerr_ros.studies.params import candidate_mapping

    if not compiled_available():
        pytest.skip("the shortcut runs with the compiled kernel only")
    spec = rpr_spec()
    settings = ScoringSettings(spec.orientations, spec.step, spec.method)
    design = design_from_mapping(candidate_mapping(spec, {"eps": 2.0e-4}))
    poses = scoring.required_poses(design, settings)
    blocks = [slice(0, len(poses) // 2), slice(len(poses) // 2, len(poses))]
    corners = local_max_errors(design, poses, "corners", backend="compiled")
    values = corners_first.node_values_of(corners)
    nodes = corners_first.decisive_nodes(values, blocks)
    assert 0 < nodes.size < 0.2 * len(poses)
    full = local_max_errors(design, poses, "auto", backend="compiled")
    ok = np.flatnonzero(full.status == Status.OK)
    order = ok[np.argsort(full.max_position_error[ok], kind="stable")]
    for rank in (*corners_first.percentile_ranks(ok.size), ok.size - 1):
        assert order[rank] in nodes


def brute_force_decisive(values, blocks, agreement, excess, measure_agreement) -> set[int]:
    """decisive_nodes from its definition, node by node with sorted lists (no partition,
    no masks): a node can hold a statistic when its value's interval [v (1 - agreement),
    v (1 + excess)] meets the statistic's own possible range."""
    ok = [i for i in range(len(values.status)) if values.status[i] == Status.OK]
    found: set[int] = set()

    def maximum(array, members):
        if members:
            top_low = max(array[i] * (1 - agreement) for i in members)
            found.update(i for i in members if array[i] * (1 + excess) >= top_low)

    for array in (values.position, values.orientation):
        maximum(array, ok)
        for block in blocks:
            maximum(array, [i for i in ok if block.start <= i < block.stop])
    if ok:
        virtual = (len(ok) - 1) * 0.95
        first, second = math.floor(virtual), min(math.floor(virtual) + 1, len(ok) - 1)
        lows = sorted(values.position[i] * (1 - agreement) for i in ok)
        highs = sorted(values.position[i] * (1 + excess) for i in ok)
        found.update(
            i
            for i in ok
            if values.position[i] * (1 + excess) >= lows[first]
            and values.position[i] * (1 - agreement) <= highs[second]
        )
    measures = {i: abs(m) for i, m in enumerate(values.min_type2_measure) if math.isfinite(abs(m))}
    if measures:
        slack = {i: m * agreement + measure_agreement for i, m in measures.items()}
        least = min(m + slack[i] for i, m in measures.items())
        found.update(i for i, m in measures.items() if m - slack[i] <= least)
    return found


@pytest.mark.parametrize("field", ["smooth", "flat", "ties"])
def test_decisive_nodes_match_their_definition(field):
    """decisive_nodes (one mask pass) against its definition evaluated node by node, on
    fields with nodes not OK (NaN errors, some without a measure), a flat one (every node
    within the edge excess of the maximum) and one with exact ties."""
    from parerr_ros.studies import corners_first

    rng = np.random.default_rng({"smooth": 1, "flat": 2, "ties": 3}[field])
    count = 600
    status = np.where(rng.random(count) < 0.1, int(Status.UNREACHABLE), int(Status.OK))
    status[rng.random(count) < 0.03] = int(Status.SINGULAR)
    base = {
        "smooth": 1e-5 * (1 + rng.random(count)),
        "flat": 1e-5 * (1 + 1e-4 * rng.random(count)),
        "ties": 1e-5 * rng.integers(1, 6, count).astype(float),
    }[field]
    ok = status == int(Status.OK)
    measure = rng.random(count) * np.where(rng.random(count) < 0.05, np.nan, 1.0)
    measure[rng.integers(0, count, 4)] = 1e-13  # several nearly equal least measures
    values = corners_first.NodeValues(
        status=status.astype(np.uint8),
        position=np.where(ok, base, np.nan),
        orientation=np.where(ok, base[::-1] * 30.0, np.nan),
        nominal_joints=np.zeros((count, 3)),
        min_type2_measure=measure,
        decisive=count,
    )
    blocks = [slice(0, 250), slice(250, 600)]
    nodes = corners_first.decisive_nodes(values, blocks)
    expected = brute_force_decisive(
        values,
        blocks,
        corners_first.CORNER_AGREEMENT,
        corners_first.EDGE_EXCESS,
        corners_first.MEASURE_AGREEMENT,
    )
    assert nodes.tolist() == sorted(expected)
    if field == "flat":
        assert len(expected) > 0.5 * ok.sum()  # the wide band this field is for


def test_certified_objective_is_a_direct_certify_call(client, tmp_path):
    """certified_worst_position_error: the row holds what certify() gives for the design over
    the required workspace and orientation range, with its gap and budget from the spec, and
    bounds the grid's worst node from above."""
    from parerr_ros.maps.certify import certify
    from parerr_ros.studies.params import candidate_mapping

    spec = study_from_mapping(
        {
            "name": "certified",
            "base": "paper-3prr",
            "workspace": {
                "region": {"type": "disk", "radius": 0.03},
                "orientations": [0.0, 0.05],
                "step": 0.01,
            },
            "joints": {"max_stroke": 0.76},
            "parameters": [
                {"path": "legs[*].link_length", "values": [0.40, 0.43, 0.46], "name": "link"}
            ],
            "objective": "certified_worst_position_error",
            "certify": {"gap": 0.05, "max_seconds": 60},
            "search": {"strategy": "grid", "include_base": False},
        }
    )
    assert (spec.certify_gap, spec.certify_seconds) == (0.05, 60)
    summary = run_study(spec, tmp_path, client)
    rows = pq.read_table(tmp_path / "results.parquet").to_pylist()
    assert len(rows) == 3 and all(row["status"] == "ok" for row in rows)
    for row in rows:
        design = design_from_mapping(candidate_mapping(spec, {"link": row["link"]}))
        bound = certify(design, design.workspace, (0.0, 0.05), gap=0.05, max_seconds=60)
        assert row["certified_worst_position_error"] == bound.position_upper
        assert row["certified_position_lower"] == bound.position_lower.value
        assert row["certified_reached"] == bound.reached
        assert row["certified_flagged_fraction"] == bound.flagged_fraction
        assert row["certified_worst_position_error"] >= row["worst_position_error"] > 0
    best = min(rows, key=lambda row: row["certified_worst_position_error"])
    assert summary["best"]["design_id"] == best["design_id"]
    assert summary["best"]["certified_reached"] == best["certified_reached"]


def test_certify_settings_are_checked():
    mapping = tiny_mapping()
    mapping["certify"] = {"gap": 0.05}
    with pytest.raises(StudyError) as error:
        study_from_mapping(mapping)
    assert "certify: only with objective: certified_worst_position_error" in str(error.value)
    mapping["objective"] = "certified_worst_position_error"
    mapping["certify"] = {"gap": -1, "budget": 3}
    with pytest.raises(StudyError) as error:
        study_from_mapping(mapping)
    text = str(error.value)
    assert "certify.gap" in text and "certify.budget: unknown field" in text


def test_required_poses_are_cached_per_exact_workspace():
    """Two workspaces 1e-9 m apart are two cache entries (the printed key it had merged
    them: numpy prints 8 digits), and each gets the grid of its own workspace."""
    from parerr_ros.accuracy.workspace import RectangleWorkspace
    from parerr_ros.studies import scoring

    settings = ScoringSettings(orientations=(0.0,), step=0.01, method="corners", edge_points=21)
    design = load_design("paper-3rpr")
    # the nodes x = 0.1 m are inside the second rectangle, not the first (margin 1e-9 m)
    lower = np.array([-0.1, -0.1])
    first = RectangleWorkspace(lower=lower, upper=np.array([0.1 + 0.5e-9, 0.1]))
    second = RectangleWorkspace(lower=lower, upper=np.array([0.1 + 1.5e-9, 0.1]))
    assert repr(first) == repr(second)  # what the cache key was before
    counts = []
    for workspace in (first, second, first):
        moved = dataclasses.replace(design, workspace=workspace)
        poses = scoring.cached_required_poses(moved, settings)
        assert np.array_equal(poses, scoring.required_poses(moved, settings))
        counts.append(len(poses))
    assert counts[0] == counts[2] != counts[1]
