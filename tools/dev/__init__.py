"""Developer tools that read and write the source tree (docs/): run from a checkout; the wheel leaves
maglev.dev out (pyproject.toml)."""
