"""Choosing the dead-reckoning parameters on annotated walks, and leave-one-walk-out figures.

Two stages, each a coordinate search (every name in turn takes the candidate that lowers the cost;
sweeps repeat until none changes) from the middle candidate of every name:

1. :data:`STRIDE_GRID`, the stance-phase parameters, on stride detection: cost 1 − F1 of the
   annotated stride ends over the walks;
2. :data:`GRID`, the zero-velocity, rest, filter and HDE parameters, on position: cost the mean
   over the walks of their mean per-stride error (:data:`WIDE_GRID` adds the names set by design).

:func:`leave_one_out` chooses a set for every walk on the other walks only, so the walk's figure
comes from parameters it did not see; :func:`choose` on all walks gives the defaults.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import numpy as np

from .evaluation import AnnotatedWalk, f1_score, walk_errors
from .plugin import ZuptParams
from .zupt import Detection, detect

STRIDE_GRID: dict[str, tuple] = {
    "detector.phase_fraction": (0.3, 0.4, 0.5),
    "detector.min_swing_s": (0.2, 0.3, 0.4),
}
GRID: dict[str, tuple] = {
    "detector.zupt_factor": (1.25, 1.5, 2.0, 3.0),
    "detector.zupt_fraction": (0.05, 0.1, 0.2),
    "detector.span_s": (1.0, 1.5, 2.5),
    "detector.window": (3, 5, 9),
    "detector.rest_factor": (1.5, 2.0, 3.0),
    "ins.sigma_acc": (0.01, 0.035, 0.1),
    "ins.sigma_gyro_deg": (0.01, 0.035, 0.1),
    "ins.sigma_zupt": (0.003, 0.01, 0.03, 0.1),
    "ins.gyro_bias0_deg": (0.03, 0.1, 0.3),
    "ins.hde.sigma_deg": (1.0, 2.0, 3.0, 5.0, 10.0),
    "ins.hde.gate_deg": (10.0, 15.0, 20.0),
    "ins.hde.straight_deg": (20.0, 45.0, 180.0),
}
# The names set by design (their defaults in the middle): searched too, they fit the other walks
# better and the left-out walk worse (docs/benchmarks/actionslam.md), so the defaults keep them out.
WIDE_GRID: dict[str, tuple] = {
    **GRID,
    "detector.rest_min_s": (0.5, 1.0, 2.0),
    "ins.acc_bias0": (0.01, 0.05, 0.2),
    "ins.acc_bias_walk": (1e-5, 1e-4, 1e-3),
    "ins.gyro_bias_walk_deg": (1e-5, 1e-4, 1e-3),
    "ins.hde.min_step": (0.1, 0.3, 0.6),
    "ins.hde.learn_steps": (3, 5, 9),
}


def get_path(params: Any, path: str) -> Any:
    """The value of a dotted parameter name (``ins.hde.sigma_deg``)."""
    for name in path.split("."):
        params = getattr(params, name)
    return params


def replace_path(params: Any, path: str, value: Any) -> Any:
    """A copy of the (nested, frozen) parameters with the dotted name set to ``value``."""
    head, _, rest = path.partition(".")
    inner = replace_path(getattr(params, head), rest, value) if rest else value
    return dataclasses.replace(params, **{head: inner})


class WalkCosts:
    """Per-walk dead-reckoning errors, computed once per parameter set and walk (the detection once
    per detector set and walk)."""

    def __init__(self, walks: list[AnnotatedWalk]):
        self.walks = {w.name: w for w in walks}
        self._cache: dict[tuple[str, str], dict] = {}
        self._found: dict[tuple[str, str], Detection] = {}

    def errors(self, params: ZuptParams, name: str) -> dict:
        key = (repr(params), name)
        if key not in self._cache:
            w = self.walks[name]
            found_key = (repr(params.detector), name)
            if found_key not in self._found:
                self._found[found_key] = detect(w.acc, w.gyro, 1.0 / float(np.median(np.diff(w.t))), params.detector)
            self._cache[key] = walk_errors(w, params.detector, params.ins, self._found[found_key])
        return self._cache[key]

    def tried(self) -> int:
        """How many parameter sets were scored (on any walk)."""
        return len({key for key, _ in self._cache})

    def cost(self, params: ZuptParams, names: list[str]) -> float:
        """Mean over the named walks of their mean per-stride error, m."""
        return float(np.mean([self.errors(params, n)["mean"] for n in names]))

    def stride_cost(self, params: ZuptParams, names: list[str]) -> float:
        """1 − F1 of the stride detection over the named walks."""
        counts = [self.errors(params, n) for n in names]
        return 1.0 - f1_score(*(sum(c[k] for c in counts) for k in ("found", "annotated", "detected")))["f1"]


def coordinate_search(cost: Callable[[Any], float], start: Any, grid: dict[str, tuple] = GRID,
                      sweeps: int = 3) -> Any:
    """The parameter set reached from ``start`` by choosing each name of ``grid`` in turn."""
    best, best_cost = start, cost(start)
    for _ in range(sweeps):  # a handful of sweeps; each tries every candidate once
        changed = False
        for path, values in grid.items():
            for value in values:
                if value == get_path(best, path):
                    continue
                trial = replace_path(best, path, value)
                c = cost(trial)
                if c < best_cost - 1e-9:
                    best, best_cost, changed = trial, c, True
        if not changed:
            break
    return best


def start(params: ZuptParams = ZuptParams()) -> ZuptParams:
    """``params`` with every searched name at the middle of its candidates (the search's start)."""
    for path, values in {**STRIDE_GRID, **WIDE_GRID}.items():
        params = replace_path(params, path, values[len(values) // 2])
    return params


def choose(costs: WalkCosts, names: list[str], grid: dict[str, tuple] = GRID,
           stride_grid: dict[str, tuple] = STRIDE_GRID) -> ZuptParams:
    """The parameter set chosen on the named walks (stride stage, then position stage)."""
    strides = coordinate_search(lambda p: costs.stride_cost(p, names), start(), stride_grid)
    return coordinate_search(lambda p: costs.cost(p, names), strides, grid)


def leave_one_out(costs: WalkCosts, grid: dict[str, tuple] = GRID,
                  stride_grid: dict[str, tuple] = STRIDE_GRID) -> dict[str, ZuptParams]:
    """For every walk, the parameter set chosen on all the other walks."""
    names = list(costs.walks)
    return {name: choose(costs, [n for n in names if n != name], grid, stride_grid) for name in names}


def changes(params: Any, reference: Any) -> dict[str, Any]:
    """The searched names whose value in ``params`` differs from ``reference``."""
    return {path: get_path(params, path) for path in {**STRIDE_GRID, **WIDE_GRID}
            if get_path(params, path) != get_path(reference, path)}
