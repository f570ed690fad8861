"""The architecture's checkable half (docs/ARCHITECTURE.md): the import contracts in pyproject.toml,
the lint, the simulator's types and where the tests read private names, so that a layering, style
or type slip fails CI rather than review."""

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent  # the venv's scripts, beside its python


def run(*cmd: str) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_import_contracts_hold():
    result = run(str(BIN / "lint-imports"), "--no-cache")
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-2000:]
    assert "0 broken" in result.stdout


def test_ruff_finds_nothing():
    result = run(sys.executable, "-m", "ruff", "check", "--no-cache", ".")
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-2000:]


def test_mypy_finds_no_type_error_in_the_simulator():
    # [tool.mypy] in pyproject.toml: flowsim_core, numba taken as untyped
    result = run(sys.executable, "-m", "mypy", "--no-incremental")
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-2000:]
    assert "Success: no issues found" in result.stdout


def test_every_package_is_installed():
    """pyproject lists its packages by hand (app/ installs as flowsim_app): a new subpackage that is
    missing there would be left out of a non-editable install, the one README's commands make."""
    import tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(config["packages"])
    for folder, name in (("flowsim_core", "flowsim_core"), ("app", "flowsim_app")):
        for init in (ROOT / folder).rglob("__init__.py"):
            package = ".".join([name, *init.parent.relative_to(ROOT / folder).parts])
            assert package in listed, f"{package} is not in pyproject's [tool.setuptools] packages"


# The tests' reads of private names: viser's only through tests/viser_internals.py (each with its
# reason there); flowsim's only these, each with its reason at the line
PRIVATE_READS_ALLOWED = {
    ("test_viewer_loop.py", "_adding"),  # a mesh build held open, so that the next add is told Busy
}


def test_the_tests_read_private_names_only_where_they_say_why():
    found = set()
    for path in sorted((ROOT / "tests").rglob("*.py")):
        if path.name == "viser_internals.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
                    and not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"))):
                found.add((path.name, node.attr))
    assert found <= PRIVATE_READS_ALLOWED, sorted(found - PRIVATE_READS_ALLOWED)
