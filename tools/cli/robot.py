"""``maglev robot``: its arguments and its command (moving here from maglev.experiment.arm)."""
from ..experiment.arm import add_arguments, main  # noqa: F401
