#!/usr/bin/env python
"""The whole chain on the BLE-RSS robot dataset: fingerprints labelled by h4lo's own poses against
fingerprints labelled by the authors' poses.

    benchmarks/labels.py [DATASET_DIR] [--plugins grid,kiss-icp] [--cache DIR]

calib3 and calib4 (the runs with LiDAR scans) get poses from each poses plugin; each trajectory is
registered to the layout by 4 control points (the authors' positions at four times spread over the
run: what a surveyor marks on the plan), the anchors are carried into that frame, the runs are cut
into buffer states and an HMM is trained on both; it then localises each held-out calibration run
(calib1, calib2: no scans, never seen) against its truth. The same HMM trained on the authors'
poses is the reference. Prints both mean errors per held-out run, their ratio (target: within
10 %), and a final JSON line.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fingerprints import Bench  # noqa: E402  (the fingerprint benchmark's sessions and training)

from h4lo.fingerprint.hmm import HmmFingerprints  # noqa: E402
from h4lo.frame import fit_points, set_frame  # noqa: E402
from h4lo.geometry import inverse, transform_points  # noqa: E402
from h4lo.params import params_dict  # noqa: E402
from h4lo.plugins import load_plugin  # noqa: E402
from h4lo.session import Session  # noqa: E402
from h4lo.stage import no_progress  # noqa: E402

LABELLED, HELD_OUT = ["calib3", "calib4"], ["calib1", "calib2"]
STATES = (0.6, 0.2, False)  # buffer states: size, buffer, fill (the fingerprint benchmark's first)


def label_with(b: Bench, plugin_name: str) -> dict:
    """Poses of calib3/calib4 by the plugin, registered by 4 control points; new sessions in ``b``."""
    plugin = load_plugin("poses", plugin_name)
    out = {}
    for run in LABELLED:
        authors = b.sessions[run].poses()
        name = f"{run}_{plugin_name}"
        shutil.copytree(b.sessions[run].path, b.work / name)
        s = Session.open(b.work / name)
        started = time.perf_counter()
        res = plugin.run(s, plugin.Params(), no_progress)
        s.write_derived("poses", res, {"plugin": plugin_name, "parameters": params_dict(plugin.Params())})
        own = s.poses()
        times = np.quantile(authors.t[(authors.t >= own.t[0]) & (authors.t <= own.t[-1])], [0.05, 0.35, 0.65, 0.95])
        src = np.column_stack([np.interp(times, own.t, own.poses[:, k]) for k in (0, 1)])
        dst = np.column_stack([np.interp(times, authors.t, authors.xy[:, k]) for k in (0, 1)])
        pose, rms = fit_points(src, dst)
        set_frame(s, pose, "ble-rss-robot layout", "4 control points (authors' positions)", {"rms_m": rms})
        aps = s.access_points()  # given in the layout frame; the session frame is now the plugin's
        xy = transform_points(inverse(pose), np.array([[v["x"], v["y"]] for v in aps.values()]))
        s.update_manifest(access_points={k: {**v, "x": float(p[0]), "y": float(p[1])}
                                         for (k, v), p in zip(aps.items(), xy)})
        b.sessions[name] = Session.open(s.path)
        out[run] = {"seconds": round(time.perf_counter() - started, 1), "control_rms_m": round(rms, 3)}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", nargs="?", type=Path,
                    default=Path(__file__).resolve().parents[1].parent / "shared" / "datasets" / "ble-rss-robot")
    ap.add_argument("--plugins", default="grid,kiss-icp")
    ap.add_argument("--cache", type=Path, help="keep the imported sessions in this folder between runs")
    args = ap.parse_args()
    hmm = HmmFingerprints()
    params = hmm.Params(bin_s=1.0)
    rows: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        b = Bench(args.dataset, Path(tmp), args.cache or Path(tmp) / "sessions", LABELLED + HELD_OUT)
        labelled = {"authors": LABELLED}
        for name in filter(None, args.plugins.split(",")):
            rows[name] = {"registration": label_with(b, name)}
            labelled[name] = [f"{r}_{name}" for r in LABELLED]
        for test in HELD_OUT:
            ref = b.evaluate(labelled["authors"], test, hmm, params, *STATES)["mean"]
            rows.setdefault("authors", {})[test] = round(ref, 3)
            line = f"held out {test}: HMM mean {ref:.3f} m with the authors' poses as labels"
            for name in labelled:
                if name == "authors":
                    continue
                err = b.evaluate(labelled[name], test, hmm, params, *STATES)["mean"]
                rows[name][test] = {"mean_m": round(err, 3), "ratio_to_authors": round(err / ref, 3)}
                line += f"; {name} {err:.3f} m ({err / ref:.2f}x)"
            print(line, flush=True)
    print(json.dumps({"benchmark": "labels", "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                      "states": STATES, "results": rows}))


if __name__ == "__main__":
    main()
