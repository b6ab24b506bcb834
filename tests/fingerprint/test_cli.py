"""``h4lo localise --name``: several models' results on one session, side by side."""

import json

from click.testing import CliRunner

from h4lo.cli import main


def test_named_outputs_keep_each_models_results(h4lo_session_with_poses, tmp_path):
    session = str(h4lo_session_with_poses.path)
    derived = h4lo_session_with_poses.path / "derived"
    cli = CliRunner()
    for fp in ("hmm", "knn"):
        out = cli.invoke(main, ["train", session, "--fingerprints", fp, "--out", str(tmp_path / fp)])
        assert out.exit_code == 0, out.output
        out = cli.invoke(main, ["localise", str(tmp_path / fp), session, "--name", fp])
        assert out.exit_code == 0 and f"derived/localisation-{fp}/estimates.csv" in out.output, out.output
    assert not (derived / "localisation").exists()  # the default output is not touched
    made = {fp: json.loads((derived / f"localisation-{fp}" / "provenance.json").read_text()) for fp in ("hmm", "knn")}
    assert [made[fp]["plugin"] for fp in ("hmm", "knn")] == ["hmm", "knn"]
    assert made["knn"]["states_plugin"] == "buffer" and made["knn"]["output"] == "knn"
    assert (derived / "localisation-knn" / "states.json").read_text() == (tmp_path / "knn" / "states.json").read_text()
    stats = {}
    for fp in ("hmm", "knn"):
        out = cli.invoke(main, ["eval", "localisation", session, "--name", fp, "--json"])
        assert out.exit_code == 0, out.output
        stats[fp] = json.loads(out.output)
    assert stats["hmm"]["mean"] != stats["knn"]["mean"]
    out = cli.invoke(main, ["localise", str(tmp_path / "knn"), session])  # the default stays where it was
    assert out.exit_code == 0 and (derived / "localisation" / "estimates.csv").is_file()
    assert (derived / "localisation-knn" / "estimates.csv").is_file()
    assert cli.invoke(main, ["check", session]).exit_code == 0
    out = cli.invoke(main, ["localise", str(tmp_path / "knn"), session, "--name", "../x"])
    assert out.exit_code == 2 and "--name '../x': expected" in out.output
    out = cli.invoke(main, ["eval", "localisation", session, "--name", "nosuch"])
    assert out.exit_code == 2 and "--name nosuch' first" in out.output
