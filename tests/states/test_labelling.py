"""Labelling RSS samples with states: on the session clock, through an unknown wearable clock."""
import json

import numpy as np

from h4lo.states.buffer import BufferStates
from h4lo.tables import format_csv_table



def test_states_stage_estimates_an_unknown_wearable_clock(h4lo_session_with_poses):
    s = h4lo_session_with_poses
    true_offset = s.manifest["clocks"]["wrist"]["offset_s"]
    rss = s.read_table("rss")
    on_wrist = {**rss, "t": np.round(rss["t"] - true_offset, 6)}  # what the wearable would log
    (s.path / "streams" / "rss.csv").write_text(format_csv_table(on_wrist))
    streams = dict(s.streams())
    streams["rss"] = {**streams["rss"], "clock": "wrist"}
    s.update_manifest(streams=streams, clocks={"wrist": {"offset_s": 0.0, "drift_ppm": 0.0, "known": False}})
    res = next(BufferStates().run_many([s], BufferStates.Params()))
    clock = json.loads(res.files["states.json"])["rss_clock"]
    assert clock["method"] == "motion-energy cross-correlation"
    assert abs(clock["estimated_offset_s"] - true_offset) < 0.05 and clock["confidence"] > 0.3
    labelled_t = np.array([float(line.split(",")[0]) for line in res.files["labels.csv"].splitlines()[1:]])
    np.testing.assert_allclose(labelled_t, rss["t"], atol=0.05)
