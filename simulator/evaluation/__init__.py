"""Evaluation: the offline report (optimum, baselines, models), markets and periods, the
time-ordered splits, and the plots."""
