"""``maglev pil``: its arguments and its command (moving here from maglev.pil.core)."""
from ..pil.core import add_arguments, main  # noqa: F401
