"""End to end: states + fingerprints stages on a simulated walk; train / localise / eval on the
real BLE-robot runs through the CLI."""
import json
import shutil

import numpy as np
from click.testing import CliRunner

from h4lo.cli import main
from h4lo.fingerprint.data import ap_positions
from h4lo.fingerprint.hmm import HmmFingerprints
from h4lo.fingerprint.knn import KnnFingerprints
from h4lo.session import Session
from h4lo.states.buffer import BufferStates
from h4lo.testing import check_fingerprints_plugin


def test_stages_on_a_simulated_walk(h4lo_session_with_poses, tmp_path):
    s = h4lo_session_with_poses
    s.write_derived("states", next(BufferStates().run_many([s], BufferStates.Params())), {"plugin": "buffer"})
    res = check_fingerprints_plugin(HmmFingerprints(), s, tmp_path)
    ev = json.loads(res.files["evaluation.json"])
    assert ev["truth"] == "ground_truth" and ev["folds"] >= 2
    # Held-out blocks of a 30 s walk: well below the chance error (random position in the walk).
    gt = s.read_trajectory("ground_truth").xy
    chance = np.mean(np.linalg.norm(gt[::20, None, :] - gt[None, ::20, :], axis=2))
    assert ev["mean"] < 0.6 * chance
    knn = KnnFingerprints().run(s, KnnFingerprints.Params())
    assert set(knn.files) >= {"model.json", "model.npz", "radio_map.csv", "estimates.csv", "evaluation.json"}


def test_train_localise_eval_on_real_runs(imported, tmp_path):
    runs = {r: tmp_path / r for r in ("calib3", "calib4")}
    for r, p in runs.items():
        shutil.copytree(imported(r), p)
    cli = CliRunner()
    means = {}
    for fp in ("hmm", "knn"):
        out = cli.invoke(main, ["train", str(runs["calib3"]), "--fingerprints", fp, "--out", str(tmp_path / fp),
                                "--set", "states.size=0.5", "--set", "fingerprints.bin_s=1", "--json"])  # anchors report at 1 Hz
        assert out.exit_code == 0, out.output
        # 6 anchors x 2 receivers: each receiver is its own channel (split_rx)
        assert json.loads(out.output)["fingerprints"]["aps"] == 12
        aps = json.loads((tmp_path / fp / "model.json").read_text())["aps"]
        assert aps[:3] == ["1/rx1", "1/rx2", "2/rx1"]
        out = cli.invoke(main, ["localise", str(tmp_path / fp), str(runs["calib4"])])
        assert out.exit_code == 0 and "error vs ground truth" in out.output, out.output
        out = cli.invoke(main, ["eval", "localisation", str(runs["calib4"]), "--json"])
        assert out.exit_code == 0, out.output
        stats = json.loads(out.output)
        assert stats["n"] > 5000 and stats["median"] <= stats["p75"] <= stats["p90"] <= stats["max"]
        assert stats["cdf"][0][1] == 0.0 and stats["cdf"][-1] == [round(stats["max"], 4), 1.0]
        means[fp] = stats["mean"]
    assert means["hmm"] < 1.0 and means["hmm"] < 0.8 * means["knn"]
    # A receiver channel sits at its access point.
    s = Session.open(runs["calib4"])
    np.testing.assert_array_equal(ap_positions(s, ["1/rx1", "1/rx2"]), ap_positions(s, ["1", "1"]))
    est = (runs["calib4"] / "derived" / "localisation" / "estimates.csv").read_text().splitlines()
    assert est[0] == "t,x,y,floor,state,p,true_x,true_y,error,true_floor"


def test_access_point_unheard_in_a_fold_is_dropped_with_a_note(tmp_path):
    """The walk of seed 1 hears ap05 in one time block only: the other folds' models leave it
    out (named in the summary and evaluation.json) instead of failing."""
    from h4lo.pipeline import run_stage, streams_digest
    from h4lo.plugins import load_plugin
    from h4lo.simulate import simulate_session
    from h4lo.stage import no_progress

    simulate_session(tmp_path / "s", seed=1, floors=1, minutes=0.5)
    s = Session.open(tmp_path / "s")
    poses = load_plugin("poses", "reference")
    run_stage(s, "poses", "reference", poses, poses.Params(), streams_digest(s), no_progress)
    s.write_derived("states", next(BufferStates().run_many([s], BufferStates.Params())), {"plugin": "buffer"})
    res = HmmFingerprints().run(s, HmmFingerprints.Params())
    ev = json.loads(res.files["evaluation.json"])
    assert ev["aps_dropped_in_folds"] == ["ap05"] and res.summary["aps_dropped_in_folds"] == "ap05"
    assert "ap05" in json.loads(res.files["model.json"])["aps"]      # the whole walk did hear it
    assert np.isfinite(ev["mean"])


def test_radio_map_leaves_out_an_access_point_nobody_heard(tmp_path):
    from h4lo.fingerprint.model import load_model, model_columns, model_files, train_radio_map

    rng = np.random.default_rng(0)
    rss = rng.normal(-60, 4, (30, 3))
    rss[:, 1] = np.nan                                   # "b" never heard in a labelled sample
    state = np.repeat(np.arange(3), 10)
    centres = np.array([[0.0, 0], [1, 0], [2, 0]])
    rm = train_radio_map(rss, state, centres, np.zeros(3, int), np.array([[0, 1], [1, 2]]), ["a", "b", "c"], 3.0, 3.0)
    assert rm.aps == ["a", "c"] and rm.dropped_aps == ("b",) and rm.mean.shape == (3, 2)
    np.testing.assert_array_equal(model_columns(rss, ["a", "b", "c"], rm), rss[:, [0, 2]])
    for name, data in model_files(rm, {}).items():
        (tmp_path / name).write_bytes(data if isinstance(data, bytes) else data.encode())
    assert load_model(tmp_path)[0].dropped_aps == ("b",)
