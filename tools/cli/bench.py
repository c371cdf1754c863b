"""``maglev bench``: its arguments and its command (moving here from maglev.bench.core)."""
from ..bench.core import add_arguments, main  # noqa: F401
