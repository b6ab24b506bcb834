"""Command ``h4lo eval localisation SESSION [--checkpoints FILE] [--name NAME] [--json]``."""
from __future__ import annotations

import json
from pathlib import Path

import click
import numpy as np

from h4lo.errors import H4loError


def _line(name: str, s: dict) -> str:
    text = (f"{name}: {s['n']} estimates: mean {s['mean']:.3f} m, median {s['median']:.3f} m, p75 {s['p75']:.3f} m, "
            f"p90 {s['p90']:.3f} m, RMSE {s['rmse']:.3f} m, CE95 {s['ce95']:.3f} m; score mean {s['score_mean']:.3f} m, "
            f"p75 {s['score_p75']:.3f} m; floor hit {100 * s['floor_hit_rate']:.1f} %")
    if s.get("room_hit_rate") is not None:
        text += f"; room hit {100 * s['room_hit_rate']:.1f} % of {s['n_in_rooms']} in named rooms"
    return text


@click.command()
@click.argument("session", type=click.Path(path_type=Path))
@click.option("--checkpoints", type=click.Path(path_type=Path),
              help="t,x,y,floor file to score at (default: the session's checkpoints.csv, when it has one).")
@click.option("--name", "output", metavar="NAME", help="The named output of 'h4lo localise --name NAME'.")
@click.option("--json", "json_mode", is_flag=True, help="Print the statistics as JSON.")
def localisation(session, checkpoints, output, json_mode):
    """Localisation error of SESSION's derived/localisation/estimates.csv (derived/localisation-NAME/
    with --name): against its ground truth at every estimate, and at its checkpoints (mean, median,
    p75, p90, RMSE, CE95, the competition score with 15 m per floor, floor and room hit rates, per floor)."""
    from h4lo.evaluate.checkpoints import read_checkpoints
    from h4lo.evaluate.localisation import error_stats, localisation_stage, position_errors
    from h4lo.evaluate.scores import localisation_scores, score_checkpoints
    from h4lo.fingerprint.data import ground_truth_at, ground_truth_floor_at
    from h4lo.session import Session
    from h4lo.tables import read_csv_table

    opened = Session.open(session)
    path = opened.derived_dir(localisation_stage(output)) / "estimates.csv"
    if not path.is_file():
        raise H4loError(f"{path}: no estimates (run 'h4lo localise MODEL_DIR {session}"
                        f"{f' --name {output}' if output else ''}' first)")
    est = read_csv_table(path, required=("t", "x", "y", "floor", "state", "p"), sorted_by="t")
    cp_path = checkpoints or (opened.path / "checkpoints.csv")
    if checkpoints is not None and not checkpoints.is_file():
        raise H4loError(f"{checkpoints}: no such checkpoints file")
    truth = ground_truth_at(opened, est["t"])
    if truth is None and not cp_path.is_file():
        raise H4loError(f"{session}: no ground_truth stream and no checkpoints.csv to compare the estimates with")
    stats: dict = {}
    if truth is not None:
        errors = position_errors(np.column_stack([est["x"], est["y"]]), truth)
        stats = error_stats(errors)
        stats.update({k: v for k, v in localisation_scores(
            np.column_stack([est["x"], est["y"]]), est["floor"], truth, ground_truth_floor_at(opened, est["t"]),
            opened.rooms()).items() if k not in stats and k != "missing"})
        stats["unexplained"] = int(np.sum(est["state"] < 0))
        stats["no_truth"] = int(np.sum(~np.isfinite(truth).all(axis=1)))
    if cp_path.is_file():
        stats["checkpoints"] = {"file": str(cp_path),
                                **score_checkpoints(est, read_checkpoints(cp_path), opened.rooms())}
    if json_mode:
        click.echo(json.dumps(stats))
        return
    if truth is not None and stats["n"] == 0 and "checkpoints" not in stats:
        raise H4loError(f"{path}: no estimate overlaps the ground truth in time")
    if truth is not None and stats["n"] > 0:
        click.echo(_line("ground truth", stats) + f" (max {stats['max']:.3f} m; {stats['unexplained']} unexplained, "
                   f"{stats['no_truth']} without truth)")
    if "checkpoints" in stats:
        click.echo(_line(f"checkpoints ({cp_path.name})", stats["checkpoints"]))
