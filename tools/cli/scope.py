"""``maglev scope``: its arguments and its command (moving here from maglev.scope.core)."""
from ..scope.core import add_arguments, main  # noqa: F401
