"""States plugin ``buffer``: the H4LO buffer algorithm over the walked path."""
from __future__ import annotations

from dataclasses import dataclass

from h4lo.params import Params, param
from h4lo.states.labelling import label_sessions


@dataclass
class BufferParams(Params):
    """Parameters of the ``buffer`` states plugin."""

    size: float = param(0.6, "side of each state's square hard boundary (m)", gt=0)
    buffer: float = param(0.2, "buffer distance around the boundary (m)", ge=0)
    max_gap: float = param(1.0, "RSS samples further than this (s) from two poses stay unlabelled", gt=0)
    lever_x: float = param(float("nan"), "tag position in the pose frame, x forward (m); NaN = manifest", finite=False)
    lever_y: float = param(float("nan"), "tag position in the pose frame, y left (m); NaN = manifest, else 0", finite=False)
    assign: str = param("boundary", "boundary: a sample in no state's square is unlabelled; nearest: nearest state",
                        choices=("boundary", "nearest"))
    fill: bool = param(False, "also cover the layout polygon where the path never went")


class BufferStates:
    """States plugin ``buffer``: the H4LO buffer algorithm."""

    name = "buffer"
    api_version = 1
    Params = BufferParams

    def run(self, session, params: BufferParams, progress=lambda d, t: None):
        return self.run_many([session], params, progress)[0]

    def run_many(self, sessions: list, params: BufferParams, progress=lambda d, t: None) -> list:
        """One state set shared by several sessions (same building frame); a result per session."""
        return label_sessions(sessions, "buffer", params.size, params.buffer, params.assign,
                              (params.lever_x, params.lever_y), params.max_gap, progress, params.fill)
