"""One way to parse a command: only the command layer parses arguments or runs as ``__main__``.

The command layer is what the import-linter contracts in pyproject.toml call
it: the modules of the top layer of ``layers`` and the faces inside their
packages (``faces``: ``train.cli``, ``plots.cli``).  Below it a module keeps
plain functions with typed arguments; read by ``ast``, nothing is imported.
"""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

import pytest

import cfsgen

PACKAGE = Path(cfsgen.__file__).resolve().parent
PARSERS = {"argparse", "typer", "click", "optparse", "getopt"}

#: Modules another issue owns that still have a ``__main__`` block; remove an entry with the block
#: (the test fails on an entry that no longer needs it).
PENDING: dict[str, str] = {}


def _pyproject() -> dict:
    for folder in (PACKAGE.parent, Path.cwd()):
        if (folder / "pyproject.toml").is_file():
            return tomllib.loads((folder / "pyproject.toml").read_text())
    pytest.skip("pyproject.toml (the import contracts) is not beside the package")


def command_layer() -> set[str]:
    """The modules and packages of the command layer, by name."""
    contracts = {c["id"]: c for c in _pyproject()["tool"]["importlinter"]["contracts"]}
    top = contracts["layers"]["layers"][0]
    names = {n.strip() for part in top.split("|") for n in part.split(":")}
    return names | set(contracts["faces"]["protected_modules"])


def _module(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _in_layer(name: str, layer: set[str]) -> bool:
    return any(name == m or name.startswith(m + ".") for m in layer)


def _is_main_block(node: ast.AST) -> bool:
    """``if __name__ == "__main__":`` (either side)."""
    if not isinstance(node, ast.If) or not isinstance(node.test, ast.Compare) or len(node.test.comparators) != 1:
        return False
    sides = [node.test.left, node.test.comparators[0]]
    names = any(isinstance(s, ast.Name) and s.id == "__name__" for s in sides)
    main = any(isinstance(s, ast.Constant) and s.value == "__main__" for s in sides)
    return names and main


def findings(path: Path) -> list[str]:
    """What in ``path`` parses arguments: an import of a parser library, a ``__main__`` block, ``sys.argv``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [f"line {node.lineno}: import {a.name}" for a in node.names if a.name.split(".")[0] in PARSERS]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0 and node.module.split(".")[0] in PARSERS:
            out.append(f"line {node.lineno}: from {node.module} import ...")
        elif _is_main_block(node):
            out.append(f"line {node.lineno}: if __name__ == '__main__'")
        elif isinstance(node, ast.Attribute) and node.attr == "argv" and isinstance(node.value, ast.Name) and node.value.id == "sys":
            out.append(f"line {node.lineno}: sys.argv")
    if path.name == "__main__.py":
        out.append("a __main__ module")
    return out


def modules_below_the_command_layer() -> dict[str, Path]:
    layer = command_layer()
    mods = {_module(p): p for p in sorted(PACKAGE.rglob("*.py"))}
    return {m: p for m, p in mods.items() if not _in_layer(m, layer)}


def test_the_command_layer_is_read_from_the_contracts():
    layer = command_layer()
    assert {"cfsgen.cli", "cfsgen.gen_cli", "cfsgen.workflow", "cfsgen.train.cli", "cfsgen.plots.cli"} <= layer
    below = modules_below_the_command_layer()
    assert "cfsgen.bench.deformed" in below and "cfsgen.plots.grid" in below and "cfsgen.cli" not in below


def test_no_module_below_the_command_layer_parses_arguments():
    bad = {m: f for m, p in modules_below_the_command_layer().items() if (f := findings(p)) and m not in PENDING}
    assert bad == {}, "\n".join(f"{m}: {'; '.join(f)}" for m, f in bad.items())


def test_pending_exceptions_are_still_needed():
    below = modules_below_the_command_layer()
    stale = [m for m in PENDING if m not in below or not findings(below[m])]
    assert stale == [], f"remove from PENDING: {stale}"


def test_the_finder_sees_each_kind(tmp_path):
    p = tmp_path / "m.py"
    p.write_text("import argparse\nfrom typer import Typer\nimport sys\nx = sys.argv\nif '__main__' == __name__:\n    pass\n")
    assert len(findings(p)) == 4
    p.write_text("import typing\nif __name__ == 'cfsgen':\n    pass\n")
    assert findings(p) == []


@pytest.mark.parametrize("command, options", [
    ("capacitance", ["--json", "--levels", "--actuator-levels", "--quick", "--graded"]),
    ("reference", ["--scene", "--fem-levels", "--json"]),
    ("order", ["--scene", "--runs", "--json"]),
    ("deformed", ["--frames", "--family", "--vy", "--fem-levels", "--panels", "--other-shells", "--json", "--rescore"]),
    ("throughput", ["--scene", "--level", "--es-level", "--frames", "--episodes-per-worker", "--workers", "--families",
                    "--no-capacitance", "--seed", "--out", "--from-run"]),
    ("consistency", ["--scene", "--family", "--frames", "--rounds", "--level", "--es-level", "--json"]),
    ("airmap", ["--scene", "--levels", "--json"]),
    ("es-grid", ["--scene", "--levels", "--z", "--extent", "--out"]),
    ("anchors", []),
    ("surface", ["--scene", "--family", "--frames", "--levels", "--mech-levels", "--h-sheet", "--h-edge", "--extrapolate",
                 "--classwise-from", "--flat", "--flat-axes", "--json"]),
])
def test_bench_help_lists_each_benchmarks_options(command, options):
    """``cfs-bench COMMAND --help`` lists the benchmark's own options (typer declares them), and runs nothing."""
    from typer.testing import CliRunner

    from cfsgen.cli import bench_app

    res = CliRunner().invoke(bench_app, [command, "--help"], terminal_width=200)
    assert res.exit_code == 0, res.output
    missing = [o for o in options if o not in res.output]
    assert missing == [], res.output


def test_one_error_line():
    from cfsgen.cli_errors import error_line, fail

    assert error_line("cfs-bench", "--runs: 'x'") == "cfs-bench: error: --runs: 'x'"
    with pytest.raises(SystemExit) as exc:
        fail("cfs-gen", "--episodes must be a positive number, got 0")
    assert exc.value.code == 2


@pytest.mark.parametrize("entry, args, says", [
    ("cfs_gen", ["--episodes", "x"], "cfs-gen: error: Invalid value for '--episodes'"),
    ("cfs_sim", ["arm", "bending", "--bogus"], "cfs-sim: error: No such option: --bogus"),
    ("cfs_train", ["force", "/nonexistent/data.nc"], "cfs-train: error: Invalid value for 'data'"),
])
def test_a_usage_error_is_the_one_error_line(tmp_path, entry, args, says):
    """typer's own parse errors, as a user meets them through the console scripts: one line, exit 2."""
    import subprocess
    import sys

    from tests.conftest import subprocess_env

    r = subprocess.run([sys.executable, "-c", f"from cfsgen.entry import {entry}; {entry}()", *args],
                       capture_output=True, text=True, timeout=120, env=subprocess_env(), cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(says), r.stderr
    assert list(tmp_path.iterdir()) == []
