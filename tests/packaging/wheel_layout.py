"""The package layout that pyproject.toml declares, read from it: which folder each package comes
from, which packages hold which data, and what the wheel must therefore contain."""
from __future__ import annotations

import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())
SETUPTOOLS = PYPROJECT["tool"]["setuptools"]
PACKAGE_DIR = SETUPTOOLS["package-dir"]
LEFT_OUT = {"maglev.dev"}   # developer tools that read and write the repository (pyproject.toml says why)


def folder(package: str) -> Path:
    """The folder a package comes from, through package-dir (its longest mapped prefix)."""
    parts = package.split(".")
    for n in range(len(parts), 0, -1):
        prefix = ".".join(parts[:n])
        if prefix in PACKAGE_DIR:
            return REPO / PACKAGE_DIR[prefix] / Path(*parts[n:])
    raise AssertionError(f"{package}: no package-dir entry maps it")


def package_of(path: Path) -> str | None:
    """The package name of a folder of the tree, or None outside the mapped folders."""
    for package, mapped in PACKAGE_DIR.items():
        root = REPO / mapped
        if path == root or root in path.parents:
            return ".".join([package, *path.relative_to(root).parts])
    return None


def left_out(package: str) -> bool:
    return any(package == p or package.startswith(p + ".") for p in LEFT_OUT)


def wheel_files() -> set[str]:
    """The files the wheel must carry for the listed packages: their modules and their package data,
    as paths inside the wheel (maglev/...)."""
    out = set()
    for package in SETUPTOOLS["packages"]:
        src = folder(package)
        patterns = ["*.py", *SETUPTOOLS.get("package-data", {}).get(package, [])]
        for pattern in patterns:
            out |= {"/".join([*package.split("."), p.name]) for p in src.glob(pattern) if p.is_file()}
    return out
