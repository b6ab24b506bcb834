"""States plugin ``buffer``: the H4LO buffer algorithm over the walked path."""
from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np

from h4lo.params import param
from h4lo.states.discretise import Cutting, buffer_centres
from h4lo.states.labelling import LabelParams, PathStates


@dataclass
class BufferParams(LabelParams):
    """Parameters of the ``buffer`` states plugin."""

    size: float = param(0.6, "side of each state's square hard boundary (m)", gt=0)
    buffer: float = param(0.2, "buffer distance around the boundary (m)", ge=0)
    assign: str = param("boundary", "boundary: a sample in no state's square is unlabelled; nearest: nearest state",
                        choices=("boundary", "nearest"))


def buffer_cutting(size: float, buffer: float, assign: str = "boundary") -> Cutting:
    """States of side ``size`` with a ``buffer`` around each: a pose outside every buffer starts a
    state; states whose buffers touch are adjacent."""
    return Cutting("buffer", size, partial(buffer_centres, size=size, buffer=buffer), reach=size / 2.0 + buffer,
                   touch=size + 2.0 * buffer, aligned_fill=False,
                   label_reach=np.inf if assign == "nearest" else size / 2.0)


class BufferStates(PathStates):
    """States plugin ``buffer``: the H4LO buffer algorithm."""

    name = "buffer"
    Params = BufferParams

    def cutting(self, params: BufferParams) -> Cutting:
        return buffer_cutting(params.size, params.buffer, params.assign)
