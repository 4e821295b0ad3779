"""Search strategies: full grid, quasi-random (Sobol, Latin hypercube), differential evolution.

Every strategy produces parameter value sets (label -> value, SI) and hands them to an
``evaluate(value_sets, batch_size) -> rows`` callable (:meth:`.runner.StudyRunner.evaluate`),
so all design evaluations go through Dask and the results table.
"""

from __future__ import annotations

import itertools
import math
import warnings
from collections.abc import Callable

import numpy as np

from .params import base_values

#: Objective value of an infeasible design is PENALTY * (1 + violation): far above any
#: error [m, rad] or stroke [m, rad] a real design has.
PENALTY = 1.0e3
#: Objective value of a design that could not be scored.
FAILED_PENALTY = 1.0e4

Evaluate = Callable[[list[dict[str, float]], int | None], list[dict]]


def grid_value_sets(spec) -> list[dict[str, float]]:
    """The full grid: ``points`` values per range (ends included) times each value list."""
    axes = []
    for parameter in spec.parameters:
        if parameter.values is not None:
            axes.append(list(parameter.values))
        else:
            count = parameter.points or spec.search.points
            if count == 1:
                axes.append([0.5 * (parameter.low + parameter.high)])
            else:
                axes.append(np.linspace(parameter.low, parameter.high, count).tolist())
    labels = spec.labels
    return [dict(zip(labels, combo, strict=True)) for combo in itertools.product(*axes)]


def unit_to_values(spec, unit: np.ndarray) -> list[dict[str, float]]:
    """Map points of the unit cube (n, d) to value sets: ranges scaled, lists indexed."""
    sets = []
    for point in np.atleast_2d(unit):
        values = {}
        for u, parameter in zip(point, spec.parameters, strict=True):
            if parameter.values is not None:
                index = min(int(u * len(parameter.values)), len(parameter.values) - 1)
                values[parameter.label] = float(parameter.values[index])
            else:
                values[parameter.label] = float(
                    parameter.low + u * (parameter.high - parameter.low)
                )
        sets.append(values)
    return sets


def qmc_value_sets(spec) -> list[dict[str, float]]:
    """``search.samples`` quasi-random designs: scrambled Sobol or Latin hypercube."""
    from scipy.stats import qmc

    dimension = len(spec.parameters)
    count = spec.search.samples
    if spec.search.strategy == "sobol":
        engine = qmc.Sobol(dimension, scramble=True, rng=spec.search.seed)
        with warnings.catch_warnings():  # a count that is not a power of 2 is fine here
            warnings.simplefilter("ignore", UserWarning)
            unit = engine.random(count)
    else:
        unit = qmc.LatinHypercube(dimension, rng=spec.search.seed).random(count)
    return unit_to_values(spec, unit)


def objective_value(row: dict, objective: str, constraints) -> float:
    """What the optimizer minimises: the objective if feasible, else a penalty that shrinks
    as the design gets closer to feasible (node fraction, stroke and metric bounds)."""
    if row["status"] != "ok":
        return FAILED_PENALTY
    if row["feasible"] and math.isfinite(row[objective]):
        return float(row[objective])
    violation = max(0.0, constraints.min_fraction_ok - row["fraction_ok"])
    for leg in (1, 2, 3):
        need = row[f"stroke_{leg}"] + 2.0 * row[f"eps_{leg}"]
        limit = constraints.max_stroke[leg - 1]
        if math.isfinite(limit) and math.isfinite(need):
            violation += max(0.0, need - limit) / limit
    for metric, bound in constraints.upper.items():
        if math.isfinite(row[metric]):
            violation += max(0.0, row[metric] - bound) / max(abs(bound), 1e-300)
    for metric, bound in constraints.lower.items():
        if math.isfinite(row[metric]):
            violation += max(0.0, bound - row[metric]) / max(abs(bound), 1e-300)
    return PENALTY * (1.0 + min(violation, 1.0))


#: ``batch_size`` asking the runner to spread a call's designs over the cluster's threads
#: (:data:`.runner.SPREAD`; not imported, so this module stays Dask-free).
SPREAD = 0


class DaskMap:
    """The ``workers=`` map-like callable for differential evolution.

    Each call gets one generation: all its candidates go to :meth:`StudyRunner.evaluate` at
    once, spread over the cluster (a few tasks per worker thread, several designs each, so
    they run in parallel and are stored as each task finishes); each candidate's objective
    value is then ``value(row)`` of its row. The optimizer's ``func`` wraps the same objective
    (:func:`optimize`), so it is not called again: that would look every row up once more.
    """

    def __init__(
        self,
        evaluate: Evaluate,
        decode: Callable[[np.ndarray], dict],
        value: Callable[[dict], float],
    ) -> None:
        self.evaluate = evaluate
        self.decode = decode
        self.value = value

    def __call__(self, func, iterable) -> list[float]:
        rows = self.evaluate([self.decode(np.asarray(x)) for x in iterable], SPREAD)
        return [self.value(row) for row in rows]


def optimize(spec, evaluate: Evaluate) -> dict:
    """Minimise ``spec.objective`` under the constraints with differential evolution.

    Range parameters are continuous; a value list is an integer index into the list. The
    base design seeds the population (``x0``) when ``include_base`` is set and it lies in
    the bounds.

    Returns:
        ``{"nfev", "nit", "message", "fun", "x"}`` of the optimizer (x as a value set).
    """
    from scipy.optimize import differential_evolution

    bounds, integrality = [], []
    for parameter in spec.parameters:
        if parameter.values is not None:
            bounds.append((0.0, float(len(parameter.values) - 1)))
            integrality.append(True)
        else:
            bounds.append((parameter.low, parameter.high))
            integrality.append(False)

    def decode(x: np.ndarray) -> dict[str, float]:
        values = {}
        for value, parameter in zip(x, spec.parameters, strict=True):
            if parameter.values is not None:
                index = int(np.clip(round(float(value)), 0, len(parameter.values) - 1))
                values[parameter.label] = float(parameter.values[index])
            else:
                values[parameter.label] = float(value)
        return values

    def objective_of(row: dict) -> float:
        return objective_value(row, spec.objective, spec.constraints)

    def func(x: np.ndarray) -> float:
        return objective_of(evaluate([decode(x)], 1)[0])

    x0 = None
    if spec.search.include_base:
        start = base_values(spec)
        encoded = []
        for parameter in spec.parameters:
            value = start[parameter.label]
            if parameter.values is not None:
                encoded.append(float(np.argmin(np.abs(np.subtract(parameter.values, value)))))
            else:
                encoded.append(value)
        inside = all(lo <= v <= hi for v, (lo, hi) in zip(encoded, bounds, strict=True))
        x0 = np.array(encoded) if inside else None
    result = differential_evolution(
        func,
        bounds,
        maxiter=spec.search.maxiter,
        popsize=spec.search.popsize,
        tol=spec.search.tol,
        rng=spec.search.seed,
        polish=False,
        updating="deferred",
        workers=DaskMap(evaluate, decode, objective_of),
        integrality=integrality if any(integrality) else None,
        x0=x0,
        init="sobol",
    )
    return {
        "nfev": int(result.nfev),
        "nit": int(result.nit),
        "message": str(result.message),
        "fun": float(result.fun),
        "x": decode(result.x),
    }


def run_search(spec, evaluate: Evaluate) -> dict:
    """Run the spec's strategy, the base design included when ``include_base`` (scored first,
    or with the optimizer's first generation, which it seeds); info dict."""
    info: dict = {"strategy": spec.search.strategy}
    base = [base_values(spec)] if spec.search.include_base else []
    if spec.search.strategy in ("grid", "sobol", "lhs"):
        if base:
            evaluate(base, 1)
        sets = grid_value_sets(spec) if spec.search.strategy == "grid" else qmc_value_sets(spec)
        evaluate(sets, None)
    else:
        info["optimizer"] = optimize(spec, evaluate)
        if base:
            # The base seeds the first generation and is scored with it; this finds its row
            # (scored alone only when it lies outside the bounds). Scored before the search,
            # it was a round trip of its own while the workers loaded their kernels.
            evaluate(base, 1)
    return info
