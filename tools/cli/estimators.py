"""``maglev estimators``: its arguments and its command (moving here from maglev.experiment.estimators)."""
from ..experiment.estimators import add_arguments, main  # noqa: F401
