import os
from pathlib import Path

import pytest

MP_HARNESS = Path(__file__).resolve().parents[1] / "micropython"


@pytest.fixture(scope="session")
def runtime():
    """(node, runtime folder) of the stand-in: the npm runtime tests/micropython installs (the same
    package-lock.json: test_bundle.py holds the two equal), found by maglev.pil.runtime as a user's would be.
    A missing node or registry is a failure, not a skip."""
    from maglev.pil.runtime import ensure_runtime

    os.environ["MAGLEV_MICROPYTHON_RUNTIME"] = str(MP_HARNESS)
    try:
        return ensure_runtime()
    except Exception as exc:   # UsageError (no node) or a failed npm ci
        pytest.fail(f"the stand-in's runtime: {exc}")
