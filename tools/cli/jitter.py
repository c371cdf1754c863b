"""``maglev jitter``: its arguments and its command (moving here from maglev.realtime.jitter)."""
from ..realtime.jitter import add_arguments, main  # noqa: F401
