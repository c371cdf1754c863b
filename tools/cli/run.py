"""``maglev run``: its arguments and its command (moving here from maglev.realtime.session)."""
from ..realtime.session import add_arguments, main  # noqa: F401
