"""The states stage's files, written and read: ``states.json`` (the states and their adjacency)
and ``labels.csv`` (one row per RSS sample with its position and state).

Every reader of these files (the fingerprint plugins, the report, the plugin contract checks)
goes through :func:`read_states` and :func:`read_labels`.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from h4lo.errors import H4loError
from h4lo.jsonfiles import read_json, records
from h4lo.tables import Table, read_csv_table

if TYPE_CHECKING:
    from h4lo.states.discretise import StateSet

LABEL_COLUMNS = ("t", "ap", "tag", "rssi", "x", "y", "floor", "state")
"""The columns of ``labels.csv``; ``state`` is -1 for an unlabelled sample."""


@dataclass
class States:
    """``states.json`` as columns (one entry per state, ids = row indices), the adjacency pairs,
    the count of unlabelled samples and the building frame the states are in."""

    id: np.ndarray
    x: np.ndarray
    y: np.ndarray
    size: np.ndarray
    floor: np.ndarray
    n_samples: np.ndarray
    n_poses: np.ndarray
    adjacency: np.ndarray  # (E, 2) state ids
    unlabelled: int
    frame: str | None = None  # None in a document that does not say
    kind: list[str] | None = None  # "path" or "fill" per state (None when the document has none)
    room: list[str] | None = None  # the room each state lies in ("" = none; None when unnamed)

    def __len__(self) -> int:
        return len(self.id)

    @property
    def centres(self) -> np.ndarray:
        """State centres ``(S, 2)``."""
        return np.column_stack([self.x, self.y])

    def on_floor(self, floor: int) -> np.ndarray:
        """Boolean mask of the states on ``floor``."""
        return self.floor == floor


def states_json(st: StateSet, n_samples: np.ndarray, n_poses: np.ndarray, unlabelled: int,
                extra: dict | None = None) -> str:
    """``states.json`` text as in docs/architecture.md."""
    doc = {
        "states": [{"id": int(i), "x": float(c[0]), "y": float(c[1]), "size": float(st.size),
                    "floor": int(f), "n_samples": int(ns), "n_poses": int(npo),
                    "kind": str(st.kind[i]) if st.kind is not None else
                    ("path" if st.n_path < 0 or i < st.n_path else "fill"),
                    **({"room": st.room[i]} if st.room is not None else {})}
                   for i, (c, f, ns, npo) in enumerate(zip(st.centres, st.floor, n_samples, n_poses))],
        "adjacency": st.adjacency.tolist(),
        "unlabelled": int(unlabelled),
    }
    doc.update(extra or {})
    return json.dumps(doc, indent=1)


def read_states(path: Path) -> States:
    """``states.json`` validated: H4loError naming the file and the entry that is wrong."""
    doc = read_json(path, required=("states", "adjacency"))
    cols = records(path, doc, "states", ("id", "x", "y", "size", "floor", "n_samples"))
    bad = ~np.isfinite(np.column_stack([cols["x"], cols["y"], cols["size"]])).all(axis=1)
    if bad.any():
        raise H4loError(f"{path}: states[{int(np.argmax(bad))}] expected finite x, y and size")
    n_poses = np.array([float(s.get("n_poses", 0)) for s in doc["states"]])
    try:
        adjacency = np.array(doc["adjacency"], dtype=float).reshape(-1, 2)
    except (TypeError, ValueError):
        raise H4loError(f"{path}: 'adjacency' expected a list of [i, j] pairs") from None
    frame = doc.get("frame")
    kind = [str(e.get("kind", "path")) for e in doc["states"]]
    room = [str(e.get("room", "")) for e in doc["states"]] if any("room" in e for e in doc["states"]) else None
    return States(id=cols["id"].astype(int), x=cols["x"], y=cols["y"], size=cols["size"],
                  floor=cols["floor"].astype(int), n_samples=cols["n_samples"].astype(int),
                  n_poses=n_poses.astype(int), adjacency=adjacency.astype(int),
                  unlabelled=int(doc.get("unlabelled", 0)), frame=None if frame is None else str(frame),
                  kind=kind, room=room)


def read_labels(path: Path) -> Table:
    """``labels.csv`` validated (the columns of :data:`LABEL_COLUMNS`, sorted by time)."""
    return read_csv_table(path, required=LABEL_COLUMNS, strings=("ap", "tag"), sorted_by="t")
