"""The paper's experiments and how they are scored.

core        the two-stage maglev experiment (run_controller, run; maglev.run_experiment is built on it)
metrics     THE metric list and the metrics of a log (the stage windows, the settle time)
estimators  each controller's default velocity estimator and the estimator option's grammar
scan        the procedure that chose those defaults (``maglev estimators scan``)
arm         the 3-DOF manipulator simulation (``maglev robot``; pinocchio, the [robot] extra)
"""
