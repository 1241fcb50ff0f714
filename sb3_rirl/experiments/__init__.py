"""Experiment tooling: rl-zoo3 glue, evaluation, the comparison harness, its report and the ``rirl`` CLI.

Running (:mod:`~sb3_rirl.experiments.zoo`,
:mod:`~sb3_rirl.experiments.compare`, :mod:`~sb3_rirl.experiments.evaluation`) is kept apart from the
figures and tables drawn from its CSVs (:mod:`~sb3_rirl.experiments.report`).
"""
