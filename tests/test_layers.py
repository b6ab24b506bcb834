"""Dependencies point one way (docs/architecture.md): cli → pipeline → stages → shared → session → base.

A module imports only from its own layer or below, and a stage package never imports another stage
package: it reads another stage's artefacts through their format module (``h4lo.states.files`` for
``states.json``, ``h4lo.mapfiles`` for maps), which sits in the shared layer."""
import ast
from pathlib import Path

import h4lo

PACKAGE = Path(h4lo.__file__).parent
LAYERS = {  # layer -> the modules and packages in it (a longer name wins: h4lo.states.files is shared)
    "base": ("h4lo", "h4lo.errors", "h4lo.stage", "h4lo.params", "h4lo.geometry", "h4lo.tables",
             "h4lo.jsonfiles", "h4lo.cli_output"),
    "session": ("h4lo.session", "h4lo.mapfiles"),
    "shared": ("h4lo.plugins", "h4lo.clocks", "h4lo.rss", "h4lo.lever_arm", "h4lo.frame", "h4lo.evaluate",
               "h4lo.check", "h4lo.provenance", "h4lo.states.files", "h4lo.plans", "h4lo.rooms", "h4lo.loops",
               "h4lo.floors"),
    "stages": ("h4lo.importers", "h4lo.slam", "h4lo.reference_poses", "h4lo.states", "h4lo.fingerprint",
               "h4lo.report", "h4lo.record", "h4lo.simulate"),
    "pipeline": ("h4lo.pipeline", "h4lo.batch", "h4lo.session_edits", "h4lo.export"),
    "cli": ("h4lo.cli", "h4lo.cli_core", "h4lo.cli_batch", "h4lo.frame_cli", "h4lo.fingerprint.cli", "h4lo.report.cli",
            "h4lo.record.cli", "h4lo.export.cli", "h4lo.evaluate.slam_cli", "h4lo.evaluate.localisation_cli",
            "h4lo.edit_cli", "h4lo.serve"),
    "testing": ("h4lo.testing",),
}
RANK = {layer: i for i, layer in enumerate(LAYERS)}


def place(module: str) -> tuple[str, str]:
    """The layer of a module and the unit (package or module) it belongs to."""
    found = [(len(unit), layer, unit) for layer, units in LAYERS.items() for unit in units
             if module == unit or module.startswith(unit + ".")]
    _, layer, unit = max(found)
    return layer, unit


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(tree: ast.Module) -> list[tuple[int, str]]:
    """(line, module) of every h4lo import, in functions too, but not under ``if TYPE_CHECKING``."""
    checking = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)
                for n in ast.walk(node)}
    found = []
    for node in ast.walk(tree):
        if id(node) in checking:
            continue
        if isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").startswith("h4lo"):
            names = [f"h4lo.{a.name}" for a in node.names] if node.module == "h4lo" else [node.module]
            found += [(node.lineno, name) for name in names]
        elif isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.startswith("h4lo")]
    return found


def test_every_module_has_a_layer():
    for path in PACKAGE.rglob("*.py"):
        place(module_name(path))  # raises when a module is in no layer


def test_imports_point_down_and_no_stage_imports_another():
    wrong = []
    for path in sorted(PACKAGE.rglob("*.py")):
        layer, unit = place(module_name(path))
        for line, target in imports(ast.parse(path.read_text())):
            target_layer, target_unit = place(target)
            if RANK[target_layer] > RANK[layer] or (layer == target_layer == "stages" and unit != target_unit):
                wrong.append(f"{path.relative_to(PACKAGE.parent)}:{line}: {layer} {unit} imports {target_layer} {target}")
    assert not wrong, "\n".join(wrong)
