"""Fixtures of the executive tests: a fake monotonic clock and bodies with scripted compute time."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
