"""Exporters and the importers of the same formats: exact round trips, and what each format holds."""
import json
import shutil

import numpy as np
from click.testing import CliRunner

from h4lo.cli import main
from h4lo.session import Session


def run(*args):
    out = CliRunner().invoke(main, [str(a) for a in args])
    assert out.exit_code == 0, out.output
    return out.output


def test_uji_round_trip(mall_traces, tmp_path):
    src = Session.open(mall_traces["F2"])
    run("export", "uji", src.path, "--out", tmp_path / "a.csv")
    header = (tmp_path / "a.csv").read_text().splitlines()[0].split(",")
    assert header[-9:] == ["LONGITUDE", "LATITUDE", "FLOOR", "BUILDINGID", "SPACEID", "RELATIVEPOSITION", "USERID",
                           "PHONEID", "TIMESTAMP"]
    rows = [r.split(",") for r in (tmp_path / "a.csv").read_text().splitlines()[1:]]
    assert len(rows) == len(np.unique(src.read_table("rss")["scan"]))
    assert all(v == "100" or -120 < float(v) < 0 for r in rows for v in r[:-9])
    run("import", "uji", tmp_path / "a.csv", "--out", tmp_path / "u")
    run("export", "uji", tmp_path / "u", "--out", tmp_path / "b.csv")
    assert (tmp_path / "a.csv").read_text() == (tmp_path / "b.csv").read_text()
    u = Session.open(tmp_path / "u")
    assert u.floors()[0]["index"] == 1 and u.read_provenance("poses")["imported_by"] == "uji"


def test_ipin_round_trip_keeps_every_rss_row(mall_traces, tmp_path):
    src = Session.open(mall_traces["F4"])
    run("export", "ipin", src.path, "--out", tmp_path / "a.log")
    kinds = {line.split(";")[0] for line in (tmp_path / "a.log").read_text().splitlines()}
    assert kinds <= {"WIFI", "BLE4", "POSI"} and {"WIFI", "POSI"} <= kinds
    run("import", "ipin", tmp_path / "a.log", "--out", tmp_path / "i")
    run("export", "ipin", tmp_path / "i", "--out", tmp_path / "b.log")
    assert (tmp_path / "a.log").read_text() == (tmp_path / "b.log").read_text()
    a, b = src.read_table("rss"), Session.open(tmp_path / "i").read_table("rss")
    for col in ("t", "scan", "rssi"):
        np.testing.assert_array_equal(a[col], b[col])
    assert a["ap"].tolist() == b["ap"].tolist() and a["kind"].tolist() == b["kind"].tolist()
    assert (src.path / "checkpoints.csv").read_text() == (tmp_path / "i" / "checkpoints.csv").read_text()


def test_damaged_uji_and_ipin_input(tmp_path):
    (tmp_path / "a.csv").write_text("WAP001,LONGITUDE,LATITUDE,FLOOR,BUILDINGID,TIMESTAMP\n-60,1,2,0,0,10\n"
                                    "-61,x,2,0,0,11\n-62,1,2,0\n100,3,4,1,0,12\n")
    run("import", "uji", tmp_path / "a.csv", "--out", tmp_path / "u")
    assert Session.open(tmp_path / "u").manifest["import_counts"]["malformed_rows"] == 2
    (tmp_path / "b.csv").write_text("WAP001,FLOOR\n-60,1\n")
    out = CliRunner().invoke(main, ["import", "uji", str(tmp_path / "b.csv"), "--out", str(tmp_path / "v")])
    assert out.exit_code == 2 and "b.csv:1: missing column(s) LONGITUDE" in out.output
    (tmp_path / "c.log").write_text("WIFI;1.0;0.9;net;aa:bb:cc:dd:ee:ff;2412;-70\nWIFI;oops\nACCE;1;1;0;0;9.8;3\n"
                                    "POSI;1.0;1;2.0;3.0;0;0\n")
    run("import", "ipin", tmp_path / "c.log", "--out", tmp_path / "i")
    s = Session.open(tmp_path / "i")
    assert s.manifest["import_counts"]["malformed_lines"] == 1 and "ACCE x1" in s.manifest["notes"]
    assert (tmp_path / "i" / "checkpoints.csv").read_text() == "t,x,y,floor\n1.0,3.0,2.0,0\n"


def test_find3_anyplace_geojson_of_a_model(mall_traces, tmp_path):
    runs = {f: tmp_path / f for f in mall_traces}
    for f, p in mall_traces.items():
        shutil.copytree(p, runs[f])
    run("train", *runs.values(), "--states", "grid", "--set", "states.size=3", "--out", tmp_path / "m")
    run("export", "find3", runs["F2"], "--out", tmp_path / "f.jsonl", "--family", "mall")
    docs = [json.loads(line) for line in (tmp_path / "f.jsonl").read_text().splitlines()]
    assert docs and all(d["f"] == "mall" and d["s"]["wifi"] and isinstance(d["t"], int) for d in docs)
    run("export", "anyplace", tmp_path / "m", "--out", tmp_path / "r.txt")
    lines = (tmp_path / "r.txt").read_text().splitlines()
    assert lines[0] == "# NaN -110" and lines[1].startswith("# X, Y, HEADING, ")
    assert sorted(int(x.split()[-1]) for x in lines if x.startswith("# FLOOR")) == [1, 2, 3]
    width = len(lines[1].split(", "))
    assert all(len(x.split(", ")) == width for x in lines[2:] if not x.startswith("#"))
    run("export", "geojson", tmp_path / "m", "--out", tmp_path / "g")
    for f in (1, 2, 3):
        doc = json.loads((tmp_path / "g" / f"floor-{f}.geojson").read_text())
        kinds = [x["properties"]["feature_type"] for x in doc["features"]]
        assert kinds.count("level") == 1 and kinds.count("state") >= 3 and kinds.count("unit") > 50
    out = CliRunner().invoke(main, ["export", "ipin", str(tmp_path / "m"), "--out", str(tmp_path / "x.log")])
    assert out.exit_code == 2 and "takes a session" in out.output
