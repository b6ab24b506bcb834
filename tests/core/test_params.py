"""Nested parameters with help and bounds in field metadata (h4lo.params)."""

from dataclasses import dataclass

import pytest

from h4lo.errors import H4loError
from h4lo.params import Params, build, describe, group, param, params_dict, parse_dotted_sets
from h4lo.plugins import list_plugins, load_plugin


@dataclass
class Inner(Params):
    loop_every: int = param(5, "search every n-th scan", ge=1)
    window: float = param(4.0, "half-window (m)", gt=0)


@dataclass
class Outer(Params):
    resolution: float = param(0.05, "cell size (m)", gt=0)
    mode: str = param("a", "which mode", choices=("a", "b"))
    backend: Inner = group(Inner, "the back end")

    def check(self) -> None:
        if self.backend.window < self.resolution:
            raise ValueError("expected backend.window >= resolution")


def test_dotted_names_and_nested_tables_reach_the_group():
    dotted = build(Outer, {"backend.loop_every": "7", "resolution": "0.1"}, "--set poses")
    table = build(Outer, {"backend": {"loop_every": 7}, "resolution": 0.1}, "h4lo.toml [poses]")
    assert dotted == table and dotted.backend.loop_every == 7 and dotted.backend.window == 4.0
    assert params_dict(dotted)["backend"] == {"loop_every": 7, "window": 4.0}


def test_unknown_names_fail_and_a_moved_name_is_suggested():
    with pytest.raises(H4loError, match=r"--set poses.loop_every: unknown parameter.*did you mean backend.loop_every"):
        build(Outer, {"loop_every": "3"}, "--set poses")
    with pytest.raises(H4loError, match="unknown parameter"):
        build(Outer, {"backend.nope": "3"}, "--set poses")


@pytest.mark.parametrize("values, message", [
    ({"backend.loop_every": "0"}, "expected loop_every >= 1, got 0"),
    ({"resolution": "nan"}, "expected resolution to be a finite number"),
    ({"mode": "c"}, "expected mode to be one of a, b"),
    ({"backend.window": "0.01", "resolution": "0.5"}, "expected backend.window >= resolution"),
    ({"backend.loop_every": "2.5"}, "expected an int"),
])
def test_bounds_choices_and_cross_field_rules_give_one_line(values, message):
    with pytest.raises(H4loError, match=message):
        build(Outer, values, "--set poses")


def test_describe_flattens_groups_with_their_help():
    rows = {p.name: p for p in describe(Outer)}
    assert list(rows) == ["resolution", "mode", "backend.loop_every", "backend.window"]
    assert rows["backend.window"].help == "half-window (m)" and rows["backend.window"].default == 4.0


def test_set_options_keep_the_dots_after_the_stage():
    assert parse_dotted_sets(["poses.backend.loop_every=5"], "stage", "x") == {"poses": {"backend.loop_every": "5"}}


@pytest.mark.parametrize("info", list_plugins(), ids=lambda i: f"{i.group}/{i.name}")
def test_every_parameter_of_every_installed_plugin_has_help(info):
    plugin = load_plugin(info.group, info.name)
    undocumented = [p.name for p in describe(plugin.Params) if not p.help]
    assert not undocumented, f"{info.group}/{info.name}: no help for {', '.join(undocumented)}"
