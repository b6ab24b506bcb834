"""Several floors: speed transitions against dense matrices and brute force, links between floors,
jumps bound to a floor, the missing-AP detection likelihood, and a model trained across floors."""
import itertools
import json
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

from h4lo.cli import main
from h4lo.fingerprint.hmm import (HmmFingerprints, HmmParams, forward_backward, reach_kernel, speed_transitions,
                                 transitions, viterbi)
from h4lo.fingerprint.model import RadioMap, emission_loglik, walking_speed
from h4lo.session import Session


def two_floors(cross: bool = True) -> RadioMap:
    """Three states on floor 0 in a row, two on floor 1 above states 1 and 2 (linked to state 2
    when ``cross``: stairs), two access points."""
    centres = np.array([[0.0, 0.0], [2.0, 0.0], [4.0, 0.0], [2.0, 0.0], [4.0, 0.0]])
    adjacency = np.array([[0, 1], [1, 2], [3, 4]] + ([[2, 4]] if cross else []))
    mean = np.array([[-50.0, -80.0], [-60.0, -70.0], [-70.0, -60.0], [-62.0, -75.0], [-72.0, -55.0]])
    return RadioMap(["a", "b"], centres, np.array([0, 0, 0, 1, 1]), adjacency, mean, np.full((5, 2), 5.0),
                    np.full((5, 2), 4.0), np.array([3.0, 1.0, 2.0, 2.0, 1.0]))


def dense_forward_backward(ll, tr):
    T, S = ll.shape
    b = np.exp(np.asarray(ll, float))
    alpha = np.empty((T, S))
    alpha[0] = tr.prior * b[0]
    for t in range(1, T):
        alpha[t] = (alpha[t - 1] @ tr.dense(t)) * b[t]
    beta = np.ones((T, S))
    for t in range(T - 1, 0, -1):
        beta[t - 1] = tr.dense(t) @ (b[t] * beta[t])
    post = alpha * beta
    return post / post.sum(axis=1, keepdims=True), np.log(alpha[-1].sum())


def test_reach_kernel_links_floors_only_where_the_adjacency_does():
    rm = two_floors()
    K = reach_kernel(rm, 1.5).toarray()
    np.testing.assert_allclose(K.sum(axis=1), 1.0)
    cross = rm.floor[:, None] != rm.floor[None, :]
    assert set(zip(*np.nonzero(cross & (K > 0)))) == {(2, 4), (4, 2)}
    assert K[0, 1] > K[0, 2] > 0          # nearer is likelier
    assert not (cross & (reach_kernel(two_floors(cross=False), 1.5).toarray() > 0)).any()


def test_speed_transitions_match_dense_matrices_and_brute_force():
    rm = two_floors()
    obs = np.array([[-52.0, -79.0], [-61.0, np.nan], [-70.0, -58.0], [np.nan, -56.0]])
    dt = np.array([0.0, 1.0, 3.0, 0.5])
    new = np.array([True, False, False, False])
    ll, _, _ = emission_loglik(obs, rm)
    tr = speed_transitions(rm, dt, new, 1.2, 0.05, 0.5)
    for t in range(1, 4):
        np.testing.assert_allclose(tr.dense(t).sum(axis=1), 1.0)
    post, logp = forward_backward(ll, tr)
    dpost, dlogp = dense_forward_backward(ll, tr)
    np.testing.assert_allclose(post, dpost, atol=1e-12)
    assert abs(logp - dlogp) < 1e-9
    with np.errstate(divide="ignore"):
        best = max(itertools.product(range(5), repeat=4), key=lambda p: np.log(tr.prior[p[0]]) + ll[0, p[0]] + sum(
            np.log(tr.dense(t)[p[t - 1], p[t]]) + ll[t, p[t]] for t in range(1, 4)))
    np.testing.assert_array_equal(viterbi(ll, tr), best)


def test_jumps_stay_on_the_floor_so_all_observations_decide_it():
    rm = two_floors(cross=False)
    rng = np.random.default_rng(3)
    truth = np.array([3, 3, 4, 4, 4, 3])
    obs = rng.normal(rm.mean[truth], 5.0)
    obs[1] = rm.mean[1]          # one observation that alone points at floor 0
    dt = np.r_[0.0, np.full(5, 2.0)]
    new = np.r_[True, np.zeros(5, bool)]
    est = HmmFingerprints().infer(obs, dt, new, rm, HmmParams(motion="speed", speed=1.0, jump=0.2))
    assert est["floor"].tolist() == [1] * 6
    ll, _, _ = emission_loglik(obs, rm)
    post, _ = forward_backward(ll, speed_transitions(rm, dt, new, 1.0, 0.2, 1 / 3))
    np.testing.assert_allclose(post[:, 3:].sum(axis=1), post[0, 3:].sum())   # one floor mass along the sequence
    assert np.argmax(ll[1]) in (0, 1, 2)


def test_detection_likelihood_counts_what_was_not_heard():
    rm = two_floors()
    rm.mean[:] = [-60.0, -70.0]
    rm.p_heard = np.array([[0.9, 0.95]] * 3 + [[0.9, 0.02]] * 2)
    obs = np.array([[-60.0, np.nan]])
    ignore, _, _ = emission_loglik(obs, rm, "ignore")
    detect, _, _ = emission_loglik(obs, rm, "detect")
    np.testing.assert_allclose(ignore[0], ignore[0, 0])          # b left out: every state alike
    assert detect[0, 3] - detect[0, 0] > np.log(0.98 / 0.05) - 1e-9   # b missing: the floor where b is rare


def test_walking_speed_from_labelled_positions():
    t = np.arange(0.0, 60.0, 0.25)
    xy = np.column_stack([1.2 * t, np.zeros_like(t)])
    assert abs(walking_speed(t, xy, np.full(len(t), "a")) - 1.2) < 1e-9
    assert np.isnan(walking_speed(t[:1], xy[:1], np.array(["a"])))


def test_train_across_floors_estimates_the_floor(mall_traces, tmp_path):
    runs = {f: tmp_path / f for f in mall_traces}
    for f, p in mall_traces.items():
        shutil.copytree(p, runs[f])
    out = CliRunner().invoke(main, ["train", *map(str, runs.values()), "--states", "grid", "--set", "states.size=3",
                                    "--out", str(tmp_path / "m"), "--json"])
    assert out.exit_code == 0, out.output
    for f, floor in (("F2", 1), ("F4", 3)):
        out = CliRunner().invoke(main, ["localise", str(tmp_path / "m"), str(runs[f])])
        assert out.exit_code == 0, out.output
        est = (runs[f] / "derived" / "localisation" / "estimates.csv").read_text().splitlines()
        floors = {int(r.split(",")[3]) for r in est[1:] if r.split(",")[1]}
        assert floors == {floor}
        out = CliRunner().invoke(main, ["eval", "localisation", str(runs[f])])
        assert out.exit_code == 0 and "floor hit 100.0 %" in out.output, out.output
    states = Session.open(runs["F2"]).derived_dir("states") / "states.json"
    assert {s["floor"] for s in json.loads(states.read_text())["states"]} == {1, 2, 3}


def test_an_observation_another_floor_explains_does_not_move_the_trace_there():
    """One observation 300 log units likelier on floor 1 than anywhere on floor 0 (float32
    emissions shifted by the best state anywhere underflow there), no stairs between them: the
    trace stays on floor 0, the floor its other observations give, and agrees with the dense
    recursion in float64."""
    rm = two_floors(cross=False)
    ll = np.zeros((7, 5), np.float32)
    ll[:, 3:] = -100.0                # floor 0 ...
    ll[3, :3] = -300.0                # ... but for one outlier that only floor 1 explains
    ll[3, 3:] = 0.0
    dt, new = np.r_[0.0, np.full(6, 1 / 3)], np.r_[True, np.zeros(6, bool)]
    for tr in (speed_transitions(rm, dt, new, 1.0, 0.002, 1 / 3), transitions(rm, dt, new, 0.5, 0.002, 1 / 3)):
        post, logp = forward_backward(ll, tr)
        assert np.isfinite(post).all() and np.isfinite(logp)
        np.testing.assert_allclose(post[:, :3].sum(axis=1), 1.0, atol=1e-9)
        dpost, dlogp = dense_forward_backward(ll.astype(float), tr)
        np.testing.assert_allclose(post, dpost, atol=1e-9)
        assert abs(logp - dlogp) < 1e-6 * abs(dlogp)


def test_observations_of_a_floor_no_link_reaches_are_weighed_against_the_rest():
    """Without a link between the floors, a sequence keeps one floor: the one most of its
    observations give (two good on floor 0, then four on floor 1 only)."""
    rm = two_floors(cross=False)
    ll = np.zeros((6, 5), np.float32)
    ll[:2, 3:] = -300.0
    ll[2:, :3] = -300.0
    dt, new = np.r_[0.0, np.full(5, 2.0)], np.r_[True, np.zeros(5, bool)]
    post, logp = forward_backward(ll, speed_transitions(rm, dt, new, 1.0, 0.002, 1 / 3))
    assert np.isfinite(post).all() and np.isfinite(logp)
    np.testing.assert_allclose(post[:, 3:].sum(axis=1), 1.0)


def test_access_points_know_their_floor_and_height_above_it(tmp_path):
    from h4lo.fingerprint.data import ap_positions

    s = Session.create(tmp_path / "s", "s")
    s.update_manifest(floors=[{"index": 0, "name": "ground", "height": 0.0}, {"index": 1, "name": "1", "height": 3.0}],
                      access_points={"a": {"x": 1.0, "y": 2.0, "z": 2.2}, "b": {"x": 0.0, "y": 0.0, "z": 5.2},
                                     "c": {"x": 0.0, "y": 0.0, "z": 2.9, "floor": 1}},
                      frame={"x": 0.0, "y": 0.0, "yaw_deg": 0.0, "reference": "plan", "method": "transform"})
    np.testing.assert_allclose(ap_positions(s, ["a", "b", "c"]),
                               [[1.0, 2.0, 2.2, 0], [0.0, 0.0, 2.2, 1], [0.0, 0.0, -0.1, 1]])


def test_access_points_stay_in_the_building_frame_of_a_registered_session(tmp_path):
    """``[access_points]`` are building-frame positions, where the states and maps are laid
    (``[frame]`` maps the session's poses there): registering the session moves its poses, not
    the access points."""
    from h4lo.fingerprint.data import ap_positions

    s = Session.create(tmp_path / "s", "s")
    s.update_manifest(floors=[{"index": 0, "name": "ground", "height": 0.0}],
                      access_points={"a": {"x": 4.0, "y": -1.0, "z": 2.2, "floor": 0}},
                      frame={"x": 10.0, "y": 5.0, "yaw_deg": 90.0, "reference": "plan", "method": "transform"})
    np.testing.assert_allclose(ap_positions(s, ["a"]), [[4.0, -1.0, 2.2, 0]])


def test_access_points_are_used_only_with_poses_in_the_building_frame(tmp_path):
    """A SLAM's poses start at its own origin: until the session is registered (here by the
    surveyor's checkpoints) its states are not where the access points are, so the fingerprint
    stage does without their positions; a reference trajectory is in the building frame."""
    from h4lo.fingerprint.data import ap_positions
    from h4lo.frame import checkpoint_control_points, register

    s = Session.create(tmp_path / "s", "s")
    s.update_manifest(floors=[{"index": 0, "name": "ground", "height": 0.0}],
                      access_points={"a": {"x": 4.0, "y": -1.0, "z": 2.2, "floor": 0}})
    poses = s.derived_dir("poses")
    poses.mkdir(parents=True)
    t = np.arange(0.0, 20.0, 0.5)
    (poses / "trajectory.tum").write_text("".join(f"{v} {v / 4} 0 0 0 0 0 1\n" for v in t))  # along x from 0
    (poses / "provenance.json").write_text(json.dumps({"plugin": "grid"}))
    assert ap_positions(s, ["a"]) is None
    (poses / "provenance.json").write_text(json.dumps({"plugin": "reference"}))
    np.testing.assert_allclose(ap_positions(s, ["a"]), [[4.0, -1.0, 2.2, 0]])
    (poses / "provenance.json").write_text(json.dumps({"plugin": "grid"}))
    # the surveyor was at (10, 5) at t = 0 and at (10, 9) at t = 16: the walk goes along the plan's +y
    (s.path / "checkpoints.csv").write_text("t,x,y,floor\n0,10,5,0\n16,10,9,0\n")
    out = register(s, points=checkpoint_control_points(s), reference="plan")
    assert out["x"] == pytest.approx(10.0) and out["y"] == pytest.approx(5.0)
    assert out["yaw_deg"] == pytest.approx(90.0)
    np.testing.assert_allclose(ap_positions(Session.open(s.path), ["a"]), [[4.0, -1.0, 2.2, 0]])


def test_frame_by_checkpoints_names_what_is_missing(tmp_path):
    s = Session.create(tmp_path / "s", "s")
    (s.path / "checkpoints.csv").write_text("t,x,y,floor\n0,10,5,0\n")
    res = CliRunner().invoke(main, ["frame", str(s.path), "--checkpoints"])
    assert res.exit_code != 0 and "expected at least two checkpoints" in res.output
    res = CliRunner().invoke(main, ["frame", str(s.path), "--checkpoints", "--points", str(s.path / "checkpoints.csv")])
    assert res.exit_code != 0 and "exactly one of" in res.output
