"""Design studies: score and optimise robot designs over a required workspace, on Dask.

ROS-free; uses the numerical core through its public API only. Modules, one job each:

``spec``      study YAML: parsing and validation (problems named by field path), with
              ``spec_design`` (base design, required workspace, joints window),
              ``spec_parameters`` (what varies) and ``spec_model`` (the settings)
``params``    candidate design mappings from parameter values (field paths, family)
``scoring``   one design's metrics over the required workspace; feasibility
``corners_first``  the per-node values of a design (``auto`` on the decisive nodes only)
``tasks``     the Dask tasks: a batch of designs scored, one row each, never raising
``search``    grid, Sobol / Latin hypercube, differential evolution
``runner``    Dask client and task submission, streaming rows into the table
``table``     the results table (Parquet), resumable
``pareto``    Pareto front position vs orientation error, picture
``report``    best.yaml and summary entries
``study``     one study run end to end (the ``parerr study`` command is in ``cli/``)
"""

from .spec import StudyError, StudySpec, load_study, study_from_mapping


def __getattr__(name: str):
    """``run_study`` on first use, so ``parerr`` does not import pyarrow for other commands."""
    if name == "run_study":
        from .study import run_study

        return run_study
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["StudyError", "StudySpec", "load_study", "run_study", "study_from_mapping"]
