"""States plugin ``buffer``: the H4LO buffer algorithm over the walked path."""
from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np

from h4lo.params import param
from h4lo.states.discretise import Cutting
from h4lo.states.labelling import LabelParams, PathStates


@dataclass
class BufferParams(LabelParams):
    """Parameters of the ``buffer`` states plugin."""

    size: float = param(0.6, "side of each state's square hard boundary (m)", gt=0)
    buffer: float = param(0.2, "buffer distance around the boundary (m)", ge=0)
    assign: str = param("boundary", "boundary: a sample in no state's square is unlabelled; nearest: nearest state",
                        choices=("boundary", "nearest"))


def buffer_centres(xy: np.ndarray, size: float, buffer: float) -> np.ndarray:
    """The H4LO buffer algorithm on one floor's path ``xy (N, 2)``.

    Walking the path in order, a new state is centred on the pose whenever the pose lies outside
    the buffer (the square of side ``size + 2 * buffer``) of every existing state.
    """
    xy = np.asarray(xy, dtype=np.float64)
    reach = size / 2.0 + buffer
    centres = np.empty((0, 2))
    last = -1
    i = 0
    n = len(xy)
    while i < n:
        if last >= 0:
            # Skip, in one vectorised step, the run of poses still inside the last state's buffer.
            d = np.max(np.abs(xy[i:] - centres[last]), axis=1)
            out = np.flatnonzero(d > reach)
            if out.size == 0:
                break
            i += int(out[0])
        d_all = np.max(np.abs(centres - xy[i]), axis=1) if len(centres) else np.empty(0)
        inside = np.flatnonzero(d_all <= reach)
        if inside.size:
            last = int(inside[np.argmin(d_all[inside])])
        else:
            centres = np.vstack([centres, xy[i]])
            last = len(centres) - 1
        i += 1
    return centres


def buffer_cutting(size: float, buffer: float, assign: str = "boundary") -> Cutting:
    """States of side ``size`` with a ``buffer`` around each: a pose outside every buffer starts a
    state; states whose buffers touch are adjacent."""
    return Cutting("buffer", size, partial(buffer_centres, size=size, buffer=buffer), reach=size / 2.0 + buffer,
                   touch=size + 2.0 * buffer, aligned_fill=False,
                   label_reach=np.inf if assign == "nearest" else size / 2.0)


class BufferStates(PathStates, name="buffer"):
    """States plugin ``buffer``: the H4LO buffer algorithm."""

    Params = BufferParams

    def cutting(self, params: BufferParams) -> Cutting:
        return buffer_cutting(params.size, params.buffer, params.assign)
