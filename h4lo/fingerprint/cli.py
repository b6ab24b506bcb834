"""Commands ``h4lo train`` and ``h4lo localise`` (the work is done by :mod:`h4lo.pipeline`)."""
from __future__ import annotations

from pathlib import Path

import click

from h4lo.cli_batch import batch_options
from h4lo.cli_output import emit
from h4lo.errors import H4loError


def _sets(values: tuple[str, ...]) -> dict[str, dict[str, str]]:
    from h4lo.pipeline import parse_sets
    parsed = parse_sets(values)
    unknown = [k for k in parsed if k not in ("states", "fingerprints")]
    if unknown:
        raise H4loError(f"--set {unknown[0]}.…: expected states.NAME=VALUE or fingerprints.NAME=VALUE")
    return parsed


@click.command()
@click.argument("sessions", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--states", "states_name", default="buffer", show_default=True, help="States plugin.")
@click.option("--fingerprints", "fp_name", default="hmm", show_default=True, help="Fingerprints plugin.")
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Model folder to write.")
@click.option("--set", "sets", multiple=True, help="states.NAME=VALUE or fingerprints.NAME=VALUE "
              "(every plugin's parameters: h4lo plugins list --params).")
@click.option("--json", "json_mode", is_flag=True, help="Print the summary as JSON.")
def train(sessions, states_name, fp_name, out, sets, json_mode):
    """Label SESSIONS with one shared state set and train a fingerprint model on them
    (skipping what is up to date)."""
    from h4lo.cli_core import progress_factory
    from h4lo.pipeline import train as train_model
    from h4lo.session import Session

    parsed = _sets(sets)
    opened = [Session.open(p) for p in sessions]
    labelled, model = train_model(opened, states_name, fp_name, parsed, out, progress_factory(json_mode))
    summary = {"model": str(out), "states": labelled[0].summary, "fingerprints": model.summary,
               "status": {"states": labelled[0].status, "model": model.status}}
    s = model.summary
    emit(summary, json_mode, [f"trained {fp_name} on {len(opened)} session(s): {s['states']} states "
                               f"({states_name}), {s['aps']} access points, "
                               f"{s['observations']} labelled observations -> {out}"
                               + (" (up to date)" if model.status == "cached" else "")])


@click.command()
@click.argument("model_dir", type=click.Path(path_type=Path))
@click.argument("sessions", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--set", "sets", multiple=True, help="fingerprints.NAME=VALUE (default: the model's own; every "
              "plugin's parameters: h4lo plugins list --params).")
@click.option("--name", "output", metavar="NAME",
              help="Write to derived/localisation-NAME/ instead of derived/localisation/ (to compare models).")
@batch_options
@click.option("--json", "json_mode", is_flag=True, help="Print the summary as JSON.")
def localise(model_dir, sessions, sets, output, jobs, dask, json_mode):
    """Localise every RSS sample of each SESSION with the model in MODEL_DIR
    (writes derived/localisation/estimates.csv, or derived/localisation-NAME/ with --name); several
    sessions in parallel (--jobs, --dask)."""
    from h4lo.batch.tasks import Task, localise_session
    from h4lo.cli_batch import check_batch, run_batch
    from h4lo.evaluate.localisation import localisation_stage
    from h4lo.pipeline import quiet

    parsed = _sets(sets)
    if len(sessions) > 1 or dask is not None:
        check_batch(list(sessions), jobs, dask)
        model = str(model_dir.resolve() if dask else model_dir)
        tasks = [Task(str(p), localise_session, {"model": model, "session": str(p.resolve() if dask else p),
                                                 "sets": parsed, "output": output},
                      steps=(localisation_stage(output),)) for p in sessions]
        run_batch(tasks, jobs, dask, json_mode)
        return
    document = localise_session(str(model_dir), str(sessions[0]), parsed, quiet, output)
    s = document["stages"][0]["summary"]
    lines = [f"localised {s['rows']} RSS samples ({s['observations']} observations) -> {document['estimates']}"]
    if s["unexplained_fraction"] > 0.2:
        lines.append(f"warning: the model cannot explain {100 * s['unexplained_fraction']:.0f} % of the "
                     f"observations (state -1, p 0 in estimates.csv)")
    if s["unknown_aps"]:
        lines.append(f"note: access points unknown to the model were ignored: {', '.join(s['unknown_aps'])}")
    if "mean" in s:
        lines.append(f"error vs ground truth: mean {s['mean']:.2f} m, median {s['median']:.2f} m, p90 {s['p90']:.2f} m")
    if s.get("checkpoints_n"):
        lines.append(f"at {s['checkpoints_n']} checkpoints: mean {s['checkpoints_mean']:.2f} m, competition score "
                     f"{s['checkpoints_score_mean']:.2f} m, floor hit {100 * s['checkpoints_floor_hit_rate']:.0f} %")
    emit(s, json_mode, lines)
