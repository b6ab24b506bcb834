"""The states stage's files: ``states.json`` (the states and their adjacency) and ``labels.csv``."""
from __future__ import annotations

import json

import numpy as np

from h4lo.states.discretise import StateSet


def states_json(st: StateSet, n_samples: np.ndarray, n_poses: np.ndarray, unlabelled: int,
                extra: dict | None = None) -> str:
    """``states.json`` text as in docs/architecture.md."""
    doc = {
        "states": [{"id": int(i), "x": float(c[0]), "y": float(c[1]), "size": float(st.size),
                    "floor": int(f), "n_samples": int(ns), "n_poses": int(npo),
                    "kind": "path" if st.n_path < 0 or i < st.n_path else "fill"}
                   for i, (c, f, ns, npo) in enumerate(zip(st.centres, st.floor, n_samples, n_poses))],
        "adjacency": st.adjacency.tolist(),
        "unlabelled": int(unlabelled),
    }
    doc.update(extra or {})
    return json.dumps(doc, indent=1)
