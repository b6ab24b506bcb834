"""Access point names chosen by whoever runs a gateway end up in CSV files and in the report's
embedded JSON: neither may be broken by them (issue 14, item 13)."""

import json
from html.parser import HTMLParser

import numpy as np

from h4lo.fingerprint.model import RadioMap, radio_map_csv
from h4lo.report.build import _script_json
from h4lo.tables import read_csv_table

NAMES = ['ap "quoted"', "ap,with,commas", "<!--<script>", "</script><b>x", "line\nbreak", "plain"]


def test_radio_map_rows_keep_any_access_point_name(tmp_path):
    rm = RadioMap(aps=NAMES, centres=np.zeros((2, 2)), floor=np.zeros(2, int), adjacency=np.zeros((0, 2), int),
                  mean=np.full((2, len(NAMES)), -60.0), std=np.ones((2, len(NAMES))), n=np.ones((2, len(NAMES))),
                  occupancy=np.ones(2))
    path = tmp_path / "radio_map.csv"
    path.write_text(radio_map_csv(rm))
    table = read_csv_table(path, required=("state", "ap", "mean", "std", "n"), strings=("ap",))
    assert table["ap"].tolist() == NAMES * 2 and table["mean"].tolist() == [-60.0] * 2 * len(NAMES)


class ScriptText(HTMLParser):
    """The text of every <script> element, as a browser's parser splits the page."""

    def __init__(self):
        super().__init__()
        self.scripts, self._open = [], False

    def handle_starttag(self, tag, attrs):
        if tag == "script":
            self._open = True
            self.scripts.append("")

    def handle_endtag(self, tag):
        if tag == "script":
            self._open = False

    def handle_data(self, data):
        if self._open:
            self.scripts[-1] += data


def test_embedded_json_cannot_end_or_comment_out_its_script_element():
    data = {"states": [{"id": 1, "aps": {name: -60 for name in NAMES}}]}
    page = f'<script id="s" type="application/json">{_script_json(data)}</script><script>var ok = 1;</script>'
    parser = ScriptText()
    parser.feed(page)
    assert len(parser.scripts) == 2 and parser.scripts[1] == "var ok = 1;"
    assert json.loads(parser.scripts[0]) == data
    assert "<" not in parser.scripts[0]
