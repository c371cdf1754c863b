"""Fixtures of the sweep tests: a real Dask cluster, and a reference run of the small sweep."""
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from helpers import Cluster, maglev, write_spec  # noqa: E402


@pytest.fixture
def cluster(tmp_path):
    c = Cluster(tmp_path)
    try:
        yield c
    finally:
        c.close()


@pytest.fixture(scope="session")
def reference(tmp_path_factory):
    """The small sweep run locally on 2 workers: (spec path, runs.csv bytes, output folder)."""
    tmp = tmp_path_factory.mktemp("sweep-ref")
    spec = write_spec(tmp)
    out = tmp / "out"
    maglev("sweep", spec, "--out", out, "--workers", 2, "--no-progress", "--no-figures")
    return spec, (out / "runs.csv").read_bytes(), out
