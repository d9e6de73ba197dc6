"""The package order of DESIGN.md: datasets < mapping < slam < {calibration, navigation}."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RANK = {"datasets": 0, "mapping": 1, "slam": 2, "calibration": 3, "navigation": 3}


def imported_packages(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names & set(RANK)


def forbidden(importer: str, imported: str) -> bool:
    if importer == imported:
        return False
    return RANK[imported] >= RANK[importer]


def test_the_five_packages_exist():
    assert all((ROOT / name / "__init__.py").is_file() for name in RANK)


@pytest.mark.parametrize("package", sorted(RANK))
def test_imports_point_down_the_package_order(package):
    wrong = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for imported in imported_packages(path):
            if forbidden(package, imported):
                wrong.append(f"{path.relative_to(ROOT)} imports {imported}")
    assert wrong == []


def test_the_rule_itself_rejects_upward_and_sideways_imports():
    assert forbidden("datasets", "slam")
    assert forbidden("navigation", "calibration")
    assert forbidden("calibration", "navigation")
    assert not forbidden("navigation", "slam")
    assert not forbidden("slam", "mapping")


# Which package owns which command (DESIGN.md); a package that owns one has cli.py.
COMMAND_OWNERS = {
    "orchard-info": "datasets", "orchard-sim": "datasets", "orchard-replay": "datasets",
    "orchard-clean-map": "mapping",
    "orchard-odometry": "slam", "orchard-map": "slam", "orchard-localize": "slam", "orchard-posegraph": "slam",
    "orchard-calibrate": "calibration",
    "orchard-plan": "navigation", "orchard-navigate": "navigation",
}


def project_scripts() -> dict[str, str]:
    import tomllib

    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]


@pytest.mark.parametrize("package", sorted(RANK))
def test_every_package_has_its_errors_module(package):
    assert (ROOT / package / "errors.py").is_file()


def test_every_command_lives_in_the_cli_module_of_the_package_that_owns_it():
    scripts = project_scripts()
    misplaced = {name: target for name, target in scripts.items()
                 if target.split(":")[0] != f"{COMMAND_OWNERS.get(name, '?')}.cli"}
    assert misplaced == {}
    assert all((ROOT / COMMAND_OWNERS[name] / "cli.py").is_file() for name in scripts)


@pytest.mark.parametrize("name", sorted(project_scripts()))
def test_every_command_resolves_and_answers_help(name):
    import subprocess
    import sys

    module, function = project_scripts()[name].split(":")
    code = f"import sys; sys.argv = ['{name}', '--help']; from {module} import {function}; {function}()"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert "Usage" in done.stdout and "--help" in done.stdout
