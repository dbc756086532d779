"""The dependency direction of the packages (docs/architecture.md).

``onboard/`` (what flies) imports nothing of the project outside itself;
``groundstation/`` may import ``onboard/``; ``sitl_scenarios/`` (simulator,
runner, built-in vehicle, scenario data) may import both.  Every import
statement counts, at module level or inside a function, and so does a dotted
module name in a string (``importlib.import_module("...")``, ``python -m ...``).
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("onboard", "groundstation", "sitl_scenarios")
#: package -> the project packages it may import
ALLOWED = {
    "onboard": {"onboard"},
    "groundstation": {"onboard", "groundstation"},
    "sitl_scenarios": {"onboard", "groundstation", "sitl_scenarios"},
}
_STRING_MODULE = re.compile(r"^(onboard|groundstation|sitl_scenarios)(\.[A-Za-z_]\w*)+$")


def imported_packages(source: str, filename: str) -> list[tuple[int, str]]:
    """(line, top-level project package) of every import and dotted module string in ``source``."""
    tree = ast.parse(source, filename)
    found: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and _STRING_MODULE.match(node.value):
            names = [node.value]
        for name in names:
            top = name.split(".")[0]
            if top in PACKAGES:
                found.append((node.lineno, top))
    return found


def violations(root: Path) -> list[str]:
    """``file:line: pkg imports other`` for every edge against :data:`ALLOWED`."""
    out = []
    for pkg in PACKAGES:
        for f in sorted((root / pkg).rglob("*.py")):
            for line, top in imported_packages(f.read_text(encoding="utf-8"), str(f)):
                if top not in ALLOWED[pkg]:
                    out.append(f"{f.relative_to(root)}:{line}: {pkg} imports {top}")
    return out


def test_no_import_against_the_direction() -> None:
    assert violations(ROOT) == []


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("import sitl_scenarios.metrics\n", [(1, "sitl_scenarios")]),
        ("def f():\n    from groundstation.gcs import GroundStation\n", [(2, "groundstation")]),
        ("import importlib\nimportlib.import_module('sitl_scenarios.cmd_sim')\n", [(2, "sitl_scenarios")]),
        ("from onboard.control.mpc import MpcTracker\nimport numpy\n", [(1, "onboard")]),
        ("x = 'sitl_scenarios are data'\n", []),
    ],
)
def test_the_rule_sees_every_kind_of_edge(source: str, expected: list[tuple[int, str]]) -> None:
    assert imported_packages(source, "<test>") == expected


def test_a_forbidden_edge_is_reported(tmp_path: Path) -> None:
    for pkg in PACKAGES:
        (tmp_path / pkg).mkdir()
    (tmp_path / "onboard" / "bad.py").write_text("def f():\n    import groundstation.gcs\n")
    (tmp_path / "groundstation" / "ok.py").write_text("import onboard.errors\n")
    assert violations(tmp_path) == ["onboard/bad.py:2: onboard imports groundstation"]


#: Modules that may touch the world (I/O, clocks, processes, threads).
_IO_MODULES = {"time", "socket", "select", "serial", "subprocess", "os", "threading", "signal", "asyncio", "pty", "tty"}
CORES = [ROOT / "onboard" / "core", ROOT / "groundstation" / "core.py"]


def io_uses(source: str, filename: str) -> list[str]:
    """Imports of :data:`_IO_MODULES` and calls of ``open`` in ``source``."""
    found = []
    for node in ast.walk(ast.parse(source, filename)):
        if isinstance(node, ast.Import):
            found += [a.name for a in node.names if a.name.split(".")[0] in _IO_MODULES]
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] in _IO_MODULES:
            found.append(node.module)
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "open":
            found.append("open()")
    return found


def test_the_cores_do_no_io_and_read_no_clock() -> None:
    """The autonomy core and the ground core get time and bytes passed in (docs/architecture.md)."""
    files = [f for c in CORES for f in ([c] if c.is_file() else sorted(c.rglob("*.py")))]
    assert len(files) >= 5
    bad = {str(f.relative_to(ROOT)): io_uses(f.read_text(encoding="utf-8"), str(f)) for f in files}
    assert {k: v for k, v in bad.items() if v} == {}


def test_the_io_check_sees_clocks_and_files() -> None:
    assert io_uses("import time\nfrom os import path\nopen('x')\n", "<t>") == ["time", "os", "open()"]
