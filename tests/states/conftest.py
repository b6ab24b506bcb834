"""Fixtures of the states tests: a hand-drawn L-shaped path."""
import numpy as np
import pytest


@pytest.fixture
def l_path():
    """``l_path(back=False)``: along x from (0, 0) to (3, 0) in 0.1 m steps, then up to (3, 2);
    optionally back again."""

    def make(back: bool = False) -> np.ndarray:
        x = np.column_stack([np.round(np.arange(0, 31) * 0.1, 10), np.zeros(31)])
        y = np.column_stack([np.full(20, 3.0), np.round(np.arange(1, 21) * 0.1, 10)])
        path = np.vstack([x, y])
        return np.vstack([path, path[::-1]]) if back else path

    return make
