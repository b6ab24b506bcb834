"""Command ``h4lo eval localisation SESSION [--json]``."""
from __future__ import annotations

import json
from pathlib import Path

import click
import numpy as np

from h4lo.errors import H4loError


@click.command()
@click.argument("session", type=click.Path(path_type=Path))
@click.option("--name", "output", metavar="NAME", help="The named output of 'h4lo localise --name NAME'.")
@click.option("--json", "json_mode", is_flag=True, help="Print the statistics as JSON.")
def localisation(session, output, json_mode):
    """Localisation error of SESSION's derived/localisation/estimates.csv (or
    derived/localisation-NAME/ with --name) against its ground truth."""
    from h4lo.evaluate.localisation import error_stats, localisation_stage, position_errors
    from h4lo.fingerprint.data import ground_truth_at
    from h4lo.session import Session
    from h4lo.tables import read_csv_table

    opened = Session.open(session)
    path = opened.derived_dir(localisation_stage(output)) / "estimates.csv"
    if not path.is_file():
        raise H4loError(f"{path}: no estimates (run 'h4lo localise MODEL_DIR {session}"
                        f"{f' --name {output}' if output else ''}' first)")
    est = read_csv_table(path, required=("t", "x", "y", "floor", "state", "p"), sorted_by="t")
    truth = ground_truth_at(opened, est["t"])
    if truth is None:
        raise H4loError(f"{session}: no ground_truth stream to compare the estimates with")
    errors = position_errors(np.column_stack([est["x"], est["y"]]), truth)
    stats = error_stats(errors)
    stats["unexplained"] = int(np.sum(est["state"] < 0))
    stats["no_truth"] = int(np.sum(~np.isfinite(truth).all(axis=1)))
    if json_mode:
        click.echo(json.dumps(stats))
        return
    if stats["n"] == 0:
        raise H4loError(f"{path}: no estimate overlaps the ground truth in time")
    click.echo(f"{stats['n']} samples: mean {stats['mean']:.3f} m, median {stats['median']:.3f} m, "
               f"p75 {stats['p75']:.3f} m, p90 {stats['p90']:.3f} m, RMSE {stats['rmse']:.3f} m, "
               f"max {stats['max']:.3f} m ({stats['unexplained']} unexplained, {stats['no_truth']} without truth)")
