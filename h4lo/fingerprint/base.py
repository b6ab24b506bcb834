"""The base of the fingerprint plugins: the shared ``run`` / ``train`` / ``localise`` methods, the
estimates table and the time-blocked self-evaluation. A concrete plugin supplies ``Params`` and
``infer``.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import ClassVar

import numpy as np

from h4lo.errors import H4loError
from h4lo.evaluate.localisation import error_stats, position_errors
from h4lo.fingerprint.data import (RX_SEP, ap_positions, bin_states, ground_truth_at, ground_truth_floor_at,
                                   labels_with_stream_columns, observations, poses_in_building_frame, read_labels,
                                   read_states, receiver_channels, steps, wearer_acceleration)
from h4lo.fingerprint.folds import covered_stats, floor_blocks, observation_floors, piece_starts, trained_state
from h4lo.fingerprint.model import (LabelledSums, Observations, RadioMap, load_model, model_columns, model_files,
                                    radio_map_from_sums, speed_quantile, walking_speed, window_speeds)
from h4lo.fingerprint.stillness import still_probability, still_samples
from h4lo.fingerprint.walls import wall_counts
from h4lo.frame import frame_id
from h4lo.params import params_dict
from h4lo.rss import read_rss
from h4lo.stage import PluginBase, Progress, StageResult, no_progress
from h4lo.states.files import States
from h4lo.tables import format_csv_table


def estimates_table(t_rows: np.ndarray, row_bin: np.ndarray, est: dict, ok: np.ndarray,
                    truth: np.ndarray | None, true_floor: np.ndarray | None = None) -> dict:
    """One row per RSS sample: ``t x y floor state p`` (+ ``true_x true_y error``, + ``true_floor``
    when given). Rows of unexplained observations get state -1, p 0 and empty x, y."""
    rb = np.asarray(row_bin)
    good = (rb >= 0) & ok[np.maximum(rb, 0)]
    pick = lambda a, fill: np.where(good, np.asarray(a)[np.maximum(rb, 0)], fill)  # noqa: E731
    cols = {"t": np.asarray(t_rows, float), "x": pick(est["x"], np.nan), "y": pick(est["y"], np.nan),
            "floor": pick(est["floor"], -1).astype(np.int64), "state": pick(est["state"], -1).astype(np.int64),
            "p": np.round(pick(est["p"], 0.0), 6)}
    if truth is not None:
        cols["true_x"], cols["true_y"] = truth[:, 0], truth[:, 1]
        cols["error"] = position_errors(np.column_stack([cols["x"], cols["y"]]), truth)
    if true_floor is not None:
        cols["true_floor"] = np.asarray(true_floor, np.int64)
    return cols


def evaluation(cols: dict, extra: dict) -> dict:
    """``evaluation.json`` content from an estimates table with truth columns; with a
    ``true_floor`` column also the floor hit rate, the competition score and ``per_floor``."""
    out = {**error_stats(cols["error"]), **extra}
    if "true_floor" in cols:
        from h4lo.evaluate.scores import localisation_scores

        scores = localisation_scores(np.column_stack([cols["x"], cols["y"]]), cols["floor"],
                                     np.column_stack([cols["true_x"], cols["true_y"]]), cols["true_floor"])
        out.update({k: scores[k] for k in ("floor_hit_rate", "score_mean", "score_p75", "per_floor")})
    return out


def check_same_states(session, states: States, first, first_states: States) -> None:
    """Refuse a session labelled with other states, or in another frame, than the first one."""
    if states.centres.shape != first_states.centres.shape or not np.allclose(states.centres, first_states.centres):
        raise H4loError(f"{session.path}: its states differ from those of {first.path}; "
                        f"label all sessions together ('h4lo train' does)")
    if states.frame != first_states.frame:
        raise H4loError(f"{session.path}: in frame {states.frame!r}, but {first.path} is in "
                        f"{first_states.frame!r}; register both with 'h4lo frame'")


class FingerprintPlugin(PluginBase):
    """Shared ``run`` / ``train`` / ``localise``; a subclass declares its ``name`` (a class
    keyword) and defines ``Params`` and ``infer``."""

    name: ClassVar[str]

    def infer(self, rss, dt, new_seq, rm: RadioMap, params, still=None) -> dict:  # pragma: no cover
        raise NotImplementedError

    @staticmethod
    def stillness(session, t: np.ndarray, params) -> np.ndarray | None:
        """Per observation time ``t`` (session clock) the probability that the wearer was still over
        the step before it, from the wearable's accelerometer; None when the session has none or
        the model does not use it (``params.still_move`` 1 or absent), or without a session."""
        if session is None or getattr(params, "still_move", 1.0) >= 1.0:
            return None
        acc = wearer_acceleration(session)
        if acc is None:
            return None
        return still_probability(acc[0], still_samples(*acc), t)

    @staticmethod
    def _split_rx(params) -> bool:
        return bool(getattr(params, "split_rx", False))

    # -- training ------------------------------------------------------------------------
    def labelled_observations(self, session, params) -> tuple[dict, Observations, np.ndarray, list[str]]:
        """The session's labels, their observations, each observation's state, the heard APs."""
        labels = receiver_channels(labels_with_stream_columns(session, read_labels(session)), self._split_rx(params))
        aps = sorted(set(labels["ap"][labels["state"] >= 0].tolist()))
        obs = observations(labels, aps, params.bin_s)
        state = bin_states(obs.row_bin, labels["state"].astype(np.int64), len(obs))
        return labels, obs, state, aps

    def fit(self, rss: np.ndarray, state: np.ndarray, states: States, aps: list[str], params,
            ap_pos: np.ndarray | None = None, walls: np.ndarray | None = None) -> RadioMap:
        """The radio map from labelled observations (``ap_pos``: access point positions, for the
        path-loss prior of states nobody measured near; ``walls``: walls crossed between each
        state and access point, :func:`h4lo.fingerprint.walls.wall_counts`)."""
        return self.fit_sums(LabelledSums.of(rss, state, len(states), aps), states, params, ap_pos, walls)

    def fit_sums(self, sums: LabelledSums, states: States, params, ap_pos: np.ndarray | None = None,
                 walls: np.ndarray | None = None) -> RadioMap:
        """The radio map from the sums of labelled observations (what :meth:`fit` and
        :meth:`train` share; a plugin with its own prior overrides this)."""
        return radio_map_from_sums(sums, states.centres, states.floor, states.adjacency,
                                   params.std_floor, params.shrinkage, ap_pos, walls=walls)

    def _meta(self, params, states: States, sessions: list, n_obs: int) -> dict:
        return {"plugin": self.name, "params": params_dict(params), "frame": states.frame,
                "state_size": float(states.size[0]), "sessions": [str(s.manifest.get("name")) for s in sessions],
                "sessions_paths": [str(s.path) for s in sessions], "n_observations": int(n_obs)}

    def train(self, sessions: list, params, progress: Progress = no_progress):
        """A model from several sessions labelled with one shared state set, streamed: each
        session's observations are added to the sums per state and access point and dropped, so
        memory does not grow with the number of sessions. The model is the one the observations
        of all sessions at once would give (up to float rounding)."""
        states = read_states(sessions[0])
        sums = LabelledSums.empty(len(states))
        labelled_aps: set[str] = set()
        speeds = []
        for i, s in enumerate(sessions):
            check_same_states(s, read_states(s), sessions[0], states)
            labels = receiver_channels(labels_with_stream_columns(s, read_labels(s)), self._split_rx(params))
            labelled_aps |= set(labels["ap"][labels["state"] >= 0].tolist())
            heard = sorted(set(labels["ap"].tolist()))  # a labelled bin may hold one only heard in unlabelled rows
            obs = observations(labels, heard, params.bin_s)
            sums.add(obs.rss, bin_states(obs.row_bin, labels["state"].astype(np.int64), len(obs)), heard)
            speeds.append(window_speeds(labels["t"], np.column_stack([labels["x"], labels["y"]]), labels["tag"]))
            progress(i + 1, len(sessions) + 1)
        if not sums.occupancy.any():
            raise H4loError(f"{sessions[0].path}: no labelled RSS samples to train on")
        aps = sorted(labelled_aps)
        ap_pos = ap_positions(sessions[0], aps)
        rm = self.fit_sums(sums.select(aps), states, params, ap_pos,
                           wall_counts(sessions[0], states.centres, states.floor, ap_pos))
        rm.speed = speed_quantile(speeds)
        progress(len(sessions) + 1, len(sessions) + 1)
        return StageResult(files=model_files(rm, self._meta(params, states, sessions, sums.observations)),
                           summary={"states": rm.n_states, "aps": len(rm.aps), **_dropped_note(rm),
                                    **_frame_note(sessions[0]),
                                    "observations": int(sums.occupancy.sum())})

    # -- localisation --------------------------------------------------------------------
    def localise_rows(self, rss_rows: dict, rm: RadioMap, params, source: str,
                      session=None) -> tuple[Observations, dict, np.ndarray, list[str]]:
        """Estimates for RSS rows: the observations, the estimates per observation, which
        observations the model explains, and the unknown access points seen (``session``: where
        the wearer's accelerometer is read, :meth:`stillness`)."""
        if "rx" not in rss_rows and any(RX_SEP in a for a in rm.aps):
            raise H4loError(f"{source}: no 'rx' column, but the model tells the receivers of each access "
                            f"point apart ({rm.aps[0]}, ...); train it with fingerprints.split_rx=false")
        aps_seen = sorted(set(np.asarray(rss_rows["ap"]).astype(str).tolist()))
        model_aps = sorted({a.split(RX_SEP)[0] for a in rm.aps})
        unknown = [a for a in aps_seen if a not in model_aps]
        if aps_seen and len(unknown) == len(aps_seen):
            raise H4loError(f"{source}: none of its access points ({', '.join(unknown[:8])}) are in the "
                            f"model (which knows {', '.join(model_aps[:8])}); wrong model or building?")
        rss_rows = receiver_channels(rss_rows, self._split_rx(params))
        obs = observations(rss_rows, rm.aps, params.bin_s)
        if len(obs) == 0:
            raise H4loError(f"{source}: no RSS rows to localise")
        dt, new = steps(obs)
        est = self.infer(obs.rss, dt, new, rm, params, self.stillness(session, obs.t, params))
        ok = est["explained"]
        if not ok.any():
            raise H4loError(f"{source}: the model explains none of the {len(obs)} observations (every "
                            f"state is more than z_max={params.z_max:g} standard deviations away); "
                            f"wrong model, building or receiver calibration?")
        return obs, est, ok, unknown

    def localise(self, model_dir: Path, session, params):
        """Estimates for every RSS sample of ``session`` (``estimates.csv``, and
        ``evaluation.json`` when the session has ground truth)."""
        rm, meta = load_model(model_dir)
        fid = frame_id(session)
        if fid != meta.get("frame"):
            raise H4loError(f"{session.path}: in frame {fid!r}, the model {model_dir} in {meta.get('frame')!r}; "
                            f"put the session into the model's frame with 'h4lo frame'")
        rows, _ = read_rss(session)
        obs, est, ok, unknown = self.localise_rows(rows, rm, params, str(session.stream_path("rss")), session)
        truth = ground_truth_at(session, rows["t"])
        cols = estimates_table(rows["t"], obs.row_bin, est, ok, truth,
                               ground_truth_floor_at(session, rows["t"]) if truth is not None else None)
        files = {"estimates.csv": format_csv_table(cols)}
        summary = {"rows": int(len(rows["t"])), "observations": int(len(obs)),
                   "unexplained_fraction": round(float(1.0 - ok.mean()), 4), "unknown_aps": unknown,
                   "model": str(model_dir), "plugin": self.name}
        cp_path = session.path / "checkpoints.csv"
        if truth is not None or cp_path.is_file():
            ev = evaluation(cols, {"truth": "ground_truth", "estimate": getattr(params, "estimate", "knn"),
                                   "unexplained_fraction": summary["unexplained_fraction"]}) if truth is not None else {}
            if cp_path.is_file():
                from h4lo.evaluate.checkpoints import read_checkpoints
                from h4lo.evaluate.scores import score_checkpoints
                ev["checkpoints"] = score_checkpoints(cols, read_checkpoints(cp_path), session.rooms())
                summary.update({f"checkpoints_{k}": ev["checkpoints"][k]
                                for k in ("n", "mean", "score_mean", "floor_hit_rate")})
            files["evaluation.json"] = json.dumps(ev, indent=1)
            summary.update({k: ev[k] for k in ("mean", "median", "p90") if ev.get(k) is not None})
        return StageResult(files=files, summary=summary)

    # -- pipeline stage: train on this session + time-blocked self-evaluation -------------
    def run(self, session, params, progress: Progress = no_progress):
        """Model from this session's labels, and its held-out error by time-blocked
        cross-validation (``params.folds`` contiguous blocks of each floor, see
        :mod:`h4lo.fingerprint.folds`; truth = ``ground_truth`` stream when present, else the
        labels' positions)."""
        states = read_states(session)
        labels, obs, state, aps = self.labelled_observations(session, params)
        ap_pos = ap_positions(session, aps)
        walls = wall_counts(session, states.centres, states.floor, ap_pos)
        if not np.any(state >= 0):
            raise H4loError(f"{session.path}: no labelled RSS samples to train on")
        speed = walking_speed(labels["t"], np.column_stack([labels["x"], labels["y"]]), labels["tag"])
        k = min(params.folds, max(2, len(obs) // 20))
        fold = floor_blocks(observation_floors(obs, labels["floor"]), k)
        x = np.full(len(obs), np.nan)
        y, p = x.copy(), np.zeros(len(obs))
        st, fl = np.full(len(obs), -1, np.int64), np.full(len(obs), -1, np.int64)
        ok = np.zeros(len(obs), bool)
        covered = np.zeros(len(obs), bool)   # held out in a state the fold's training part has data in
        dt, new = steps(obs)
        still = self.stillness(session, obs.t, params)
        dropped: set[str] = set()     # access points a fold's training part never heard
        for f in range(k):
            test = fold == f
            train = ~test & (state >= 0)
            if not train.any():
                continue
            rm = self.fit(obs.rss[train], state[train], states, aps, params, ap_pos, walls)
            rm.speed = speed
            dropped |= set(rm.dropped_aps)
            new_f = new[test] | piece_starts(test)
            e = self.infer(model_columns(obs.rss[test], aps, rm), dt[test], new_f, rm, params,
                           None if still is None else still[test])
            x[test], y[test], p[test] = e["x"], e["y"], e["p"]
            st[test], fl[test], ok[test] = e["state"], e["floor"], e["explained"]
            covered[test] = trained_state(state, train, len(states))[test]
            progress(f + 1, k + 1)
        truth = ground_truth_at(session, labels["t"])
        truth_name, true_floor = "ground_truth", ground_truth_floor_at(session, labels["t"])
        if truth is None:
            truth, truth_name, true_floor = np.column_stack([labels["x"], labels["y"]]), "labels", labels.get("floor")
        cols = estimates_table(labels["t"], obs.row_bin, {"x": x, "y": y, "p": p, "state": st, "floor": fl},
                               ok, truth, true_floor)
        ev = evaluation(cols, {"truth": truth_name, "method": "time-blocked cross-validation per floor",
                               "folds": int(k), "unexplained_fraction": round(float(1 - ok.mean()), 4),
                               "aps_dropped_in_folds": sorted(dropped),
                               "covered": covered_stats(cols["error"], covered, obs.row_bin)})
        rm = self.fit(obs.rss, state, states, aps, params, ap_pos, walls)
        rm.speed = speed
        progress(k + 1, k + 1)
        files = model_files(rm, self._meta(params, states, [session], len(obs)))
        files["estimates.csv"] = format_csv_table(cols)
        files["evaluation.json"] = json.dumps(ev, indent=1)
        return StageResult(files=files, summary={"states": rm.n_states, "aps": len(rm.aps),
                                                 **_dropped_note(rm, dropped), **_frame_note(session),
                                                 "mean": ev["mean"], "median": ev["median"],
                                                 "p90": ev["p90"], "floor_hit_rate": ev.get("floor_hit_rate"),
                                                 **({"wall_db": round(rm.wall_db, 2)} if rm.wall_db else {}),
                                                 "truth": truth_name, "folds": int(k),
                                                 "covered_p90": ev["covered"]["p90"],
                                                 "covered_share": ev["covered"]["share"]})


def _frame_note(session) -> dict[str, str]:
    """A note when the session knows its access points' positions but its poses are not in their
    (the building's) frame, so the radio map's prior does without them."""
    if session.access_points() and not poses_in_building_frame(session):
        return {"access_points": "not used: the poses are not in the building frame (h4lo frame)"}
    return {}


def _dropped_note(rm: RadioMap, in_folds: set[str] = frozenset()) -> dict:
    """The summary's note on access points left out of the model (never heard in a labelled
    sample: of the whole training data, or of a cross-validation fold's training part)."""
    note = {}
    if rm.dropped_aps:
        note["note"] = (f"access point(s) {', '.join(rm.dropped_aps)} never heard in a labelled sample: "
                        f"left out of the model")
    if in_folds:
        note["aps_dropped_in_folds"] = " ".join(sorted(in_folds))
    return note
