"""``maglev sweep``: its arguments and its command (moving here from maglev.sweep.engine)."""
from ..sweep.engine import add_arguments, main  # noqa: F401
