"""``maglev firmware``: its arguments and its command (moving here from maglev.pil.bundle)."""
from ..pil.bundle import add_arguments, main  # noqa: F401
