"""``maglev plot``: its arguments and its command (moving here from maglev.outputs.replot)."""
from ..outputs.replot import add_arguments, main  # noqa: F401
