"""Commands ``h4lo train`` and ``h4lo localise``."""
from __future__ import annotations

import json
import time
from pathlib import Path

import click

from h4lo.cli_output import emit
from h4lo.errors import H4loError


def _sets(values: tuple[str, ...]) -> dict[str, dict[str, str]]:
    from h4lo.pipeline import parse_sets
    parsed = parse_sets(values)
    unknown = [k for k in parsed if k not in ("states", "fingerprints")]
    if unknown:
        raise H4loError(f"--set {unknown[0]}.…: expected states.NAME=VALUE or fingerprints.NAME=VALUE")
    return parsed


def _write_dir(out: Path, files: dict, provenance: dict) -> None:
    """Write a model folder (refusing a non-empty folder that is not a model)."""
    out = Path(out)
    if out.exists() and any(out.iterdir()) and not (out / "model.json").is_file():
        raise H4loError(f"{out}: exists, is not empty and is not a model; refusing to overwrite it")
    out.mkdir(parents=True, exist_ok=True)
    for rel, content in files.items():
        (out / rel).write_bytes(content.encode() if isinstance(content, str) else content)
    (out / "provenance.json").write_text(json.dumps(provenance, indent=2, default=str) + "\n")


@click.command()
@click.argument("sessions", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--states", "states_name", default="buffer", show_default=True, help="States plugin.")
@click.option("--fingerprints", "fp_name", default="hmm", show_default=True, help="Fingerprints plugin.")
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Model folder to write.")
@click.option("--set", "sets", multiple=True, help="states.NAME=VALUE or fingerprints.NAME=VALUE.")
@click.option("--json", "json_mode", is_flag=True, help="Print the summary as JSON.")
def train(sessions, states_name, fp_name, out, sets, json_mode):
    """Label SESSIONS with one shared state set and train a fingerprint model on them."""
    from h4lo.params import make_params, params_dict
    from h4lo.plugins import load_plugin
    from h4lo.session import Session
    from h4lo.stage import no_progress

    parsed = _sets(sets)
    opened = [Session.open(p) for p in sessions]
    sp = load_plugin("states", states_name)
    fp = load_plugin("fingerprints", fp_name)
    s_params = make_params(sp, parsed.get("states", {}), "--set states")
    f_params = make_params(fp, parsed.get("fingerprints", {}), "--set fingerprints")
    started = time.perf_counter()
    results = sp.run_many(opened, s_params, no_progress)
    if len(results) != len(opened):
        raise H4loError(f"states plugin {states_name!r} returned {len(results)} results for {len(opened)} sessions")
    for s, r in zip(opened, results):
        s.write_derived("states", r, {"plugin": states_name, "parameters": params_dict(s_params),
                                      "sessions": [str(x.path) for x in opened],
                                      "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
    model = fp.train(opened, f_params, no_progress)
    model.files["states.json"] = (opened[0].derived_dir("states") / "states.json").read_text()
    _write_dir(out, model.files, {"plugin": fp_name, "parameters": params_dict(f_params),
                                  "states_plugin": states_name, "states_parameters": params_dict(s_params),
                                  "sessions": [str(s.path) for s in opened], "summary": model.summary,
                                  "seconds": round(time.perf_counter() - started, 3)})
    summary = {"model": str(out), "states": results[0].summary, "fingerprints": model.summary}
    emit(summary, json_mode, [f"trained {fp_name} on {len(opened)} session(s): {model.summary['states']} states "
                               f"({states_name}), {model.summary['aps']} access points, "
                               f"{model.summary['observations']} labelled observations -> {out}"])


@click.command()
@click.argument("model_dir", type=click.Path(path_type=Path))
@click.argument("session", type=click.Path(path_type=Path))
@click.option("--set", "sets", multiple=True, help="fingerprints.NAME=VALUE (default: the model's own).")
@click.option("--json", "json_mode", is_flag=True, help="Print the summary as JSON.")
def localise(model_dir, session, sets, json_mode):
    """Localise every RSS sample of SESSION with the model in MODEL_DIR
    (writes derived/localisation/estimates.csv)."""
    from h4lo.fingerprint.model import load_model
    from h4lo.params import make_params, params_dict
    from h4lo.plugins import load_plugin
    from h4lo.session import Session
    from h4lo.stage import no_progress

    parsed = _sets(sets)
    _, meta = load_model(model_dir)
    fp = load_plugin("fingerprints", meta.get("plugin", "hmm"))
    values = {**meta.get("params", {}), **parsed.get("fingerprints", {})}
    params = make_params(fp, values, "--set fingerprints")
    opened = Session.open(session)
    started = time.perf_counter()
    result = fp.localise(Path(model_dir), opened, params)
    opened.write_derived("localisation", result, {"plugin": fp.name, "model": str(model_dir),
                                                   "parameters": params_dict(params),
                                                   "seconds": round(time.perf_counter() - started, 3),
                                                   "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
    s = result.summary
    lines = [f"localised {s['rows']} RSS samples ({s['observations']} observations) -> "
             f"{opened.derived_dir('localisation') / 'estimates.csv'}"]
    if s["unexplained_fraction"] > 0.2:
        lines.append(f"warning: the model cannot explain {100 * s['unexplained_fraction']:.0f} % of the "
                     f"observations (state -1, p 0 in estimates.csv)")
    if s["unknown_aps"]:
        lines.append(f"note: access points unknown to the model were ignored: {', '.join(s['unknown_aps'])}")
    if "mean" in s:
        lines.append(f"error vs ground truth: mean {s['mean']:.2f} m, median {s['median']:.2f} m, p90 {s['p90']:.2f} m")
    emit(s, json_mode, lines)
