"""pyproject.toml against the tree: every package-data glob matches a file, every package folder is
listed (or left out on purpose), every data file of a package is package data, and the license is
the LICENSE file's."""
from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from wheel_layout import LEFT_OUT, PACKAGE_DIR, PYPROJECT, REPO, SETUPTOOLS, folder, left_out, package_of


@pytest.mark.parametrize("package,pattern", [(p, g) for p, globs in SETUPTOOLS["package-data"].items() for g in globs])
def test_every_package_data_glob_matches_a_file(package, pattern):
    assert package in SETUPTOOLS["packages"], f"{package} has package data but is not a listed package"
    assert [p for p in folder(package).glob(pattern) if p.is_file()], f"{package}: {pattern} matches nothing"


def test_every_package_folder_is_listed_or_left_out_on_purpose():
    found = {package_of(init.parent) for mapped in PACKAGE_DIR.values()
             for init in (REPO / mapped).rglob("__init__.py")}
    listed = set(SETUPTOOLS["packages"])
    data_only = {p for p in listed if not (folder(p) / "__init__.py").is_file()}
    assert data_only <= set(SETUPTOOLS["package-data"]), "a listed folder without __init__.py holds data only"
    assert {p for p in found if not left_out(p)} == listed - data_only, \
        "add new subpackages to [tool.setuptools] packages"
    assert LEFT_OUT <= found


def _tracked_files() -> list[Path]:
    try:
        out = subprocess.run(["git", "ls-files", "-z", *PACKAGE_DIR.values()], cwd=REPO, capture_output=True,
                             check=True, timeout=60).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout: the tracked files are unknown")
    return [REPO / name for name in out.decode().split("\0") if name]


def test_every_tracked_data_file_of_a_package_is_package_data():
    """A file a command reads at run time must reach the wheel: none is forgotten by the globs."""
    missed = []
    for path in _tracked_files():
        package = package_of(path.parent)
        if path.suffix == ".py" or package is None or left_out(package):
            continue
        globs = SETUPTOOLS["package-data"].get(package, [])
        if not any(path.match(g) for g in globs):
            missed.append(str(path.relative_to(REPO)))
    assert not missed, f"data files no package-data glob ships: {missed}"


def test_license_is_mit_and_shipped():
    project = PYPROJECT["project"]
    text = (REPO / "LICENSE").read_text()
    assert project["license"] == "MIT" and project["license-files"] == ["LICENSE"]
    assert text.startswith("MIT License\n\nCopyright (c) 2026 the maglev-ftdo developers\n")
    assert "THE SOFTWARE IS PROVIDED \"AS IS\", WITHOUT WARRANTY OF ANY KIND" in text
