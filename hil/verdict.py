"""Pass/fail of a run against the scenario's [criteria]: each criterion is an upper bound on one metric."""

from __future__ import annotations

from typing import Mapping

from hil.scenario import CRITERIA


def evaluate(criteria: Mapping[str, float], metrics: Mapping) -> list[str]:
    """The failed criteria as readable lines; empty when the run passed.

    A metric that could not be computed (None, e.g. a speed that never settled) fails its bound.
    """
    failures = []
    for key, bound in criteria.items():
        metric = CRITERIA[key]
        value = metrics.get(metric)
        if value is None:
            failures.append(f"{metric} unavailable (criterion {key} = {bound})")
        elif value > bound:
            failures.append(f"{metric} = {value:.6g} > {bound:.6g} ({key})")
    return failures
