"""States plugin ``grid``: regular square cells over the walked path."""
from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np

from h4lo.params import param
from h4lo.states.discretise import Cutting
from h4lo.states.labelling import LabelParams, PathStates


@dataclass
class GridParams(LabelParams):
    """Parameters of the ``grid`` states plugin."""

    size: float = param(0.6, "cell side (m)", gt=0)


def grid_centres(xy: np.ndarray, size: float) -> np.ndarray:
    """Centres of the regular cells of side ``size`` (aligned to the origin) that ``xy`` visits."""
    cells = np.unique(np.floor(np.asarray(xy, float) / size).astype(np.int64), axis=0)
    return (cells + 0.5) * size


def grid_cutting(size: float) -> Cutting:
    """The cells of side ``size`` (aligned to the origin) the path visits; 8-neighbours are adjacent."""
    return Cutting("grid", size, partial(grid_centres, size=size), reach=size / 2.0, touch=size,
                   aligned_fill=True, label_reach=size / 2.0)


class GridStates(PathStates, name="grid"):
    """States plugin ``grid``: regular square cells."""

    Params = GridParams

    def cutting(self, params: GridParams) -> Cutting:
        return grid_cutting(params.size)
