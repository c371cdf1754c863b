"""``maglev experiment``: its arguments and its command (moving here from maglev.experiment.core)."""
from ..experiment.core import add_arguments, main  # noqa: F401
