"""JSON documents: numpy values written, bad files named with their line or entry."""
import json

import numpy as np
import pytest

from h4lo.errors import H4loError
from h4lo.jsonfiles import json_default, read_json, records


def test_numpy_values_and_paths_are_written_as_plain_json(tmp_path):
    doc = {"n": np.int64(3), "x": np.float32(0.5), "a": np.arange(3), "p": tmp_path}
    assert json.loads(json.dumps(doc, default=json_default)) == {"n": 3, "x": 0.5, "a": [0, 1, 2], "p": str(tmp_path)}
    with pytest.raises(TypeError, match="not JSON serialisable: object"):
        json.dumps({"o": object()}, default=json_default)


def test_a_damaged_document_names_its_line_or_entry(tmp_path):
    path = tmp_path / "states.json"
    path.write_text('{"states": [\n{"id": 1,\n')
    with pytest.raises(H4loError, match=r"states.json:3: expected JSON"):
        read_json(path)
    doc = {"states": [{"id": 0, "x": 1}, {"id": 1, "x": "left"}]}
    path.write_text(json.dumps(doc))
    with pytest.raises(H4loError, match=r"states\[1\].x expected a number"):
        records(path, read_json(path), "states", ("id", "x"))
    assert records(path, {"states": doc["states"][:1]}, "states", ("id", "x"))["x"].tolist() == [1.0]
