"""States plugin ``grid``: regular square cells over the walked path."""
from __future__ import annotations

from dataclasses import dataclass

from h4lo.params import Params, param
from h4lo.states.labelling import label_sessions


@dataclass
class GridParams(Params):
    """Parameters of the ``grid`` states plugin."""

    size: float = param(0.6, "cell side (m)", gt=0)
    max_gap: float = param(1.0, "RSS samples further than this (s) from two poses stay unlabelled", gt=0)
    lever_x: float = param(float("nan"), "tag position in the pose frame, x forward (m); NaN = manifest", finite=False)
    lever_y: float = param(float("nan"), "tag position in the pose frame, y left (m); NaN = manifest, else 0", finite=False)
    fill: bool = param(False, "also cover the layout polygon's unvisited cells")


class GridStates:
    """States plugin ``grid``: regular square cells."""

    name = "grid"
    api_version = 1
    Params = GridParams

    def run(self, session, params: GridParams, progress=lambda d, t: None):
        return self.run_many([session], params, progress)[0]

    def run_many(self, sessions: list, params: GridParams, progress=lambda d, t: None) -> list:
        """One grid shared by several sessions; a result per session."""
        return label_sessions(sessions, "grid", params.size, 0.0, "boundary",
                              (params.lever_x, params.lever_y), params.max_gap, progress, params.fill)
