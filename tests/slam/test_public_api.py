"""What other packages may use of h4lo.slam is declared, and the plugins keep to it."""
import ast

import h4lo.slam


def test_the_public_names_exist():
    assert all(hasattr(h4lo.slam, name) for name in h4lo.slam.__all__)


def test_plugins_import_only_the_public_slam_api(repo_root):
    for path in sorted((repo_root / "plugins").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("h4lo.slam"):
                assert node.module == "h4lo.slam", f"{path}:{node.lineno}: imports {node.module}; use h4lo.slam"
                private = [a.name for a in node.names if a.name not in h4lo.slam.__all__]
                assert not private, f"{path}:{node.lineno}: {private} are not in h4lo.slam.__all__"
