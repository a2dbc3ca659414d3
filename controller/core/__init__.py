"""The pure core: battery physics, prices, observations, accounting, optimum, baselines.

Stdlib + numpy only. No I/O, no clock reads, no environment variables, no logging set-up:
trainer, simulator and daemon all call this one implementation, so they cannot disagree.
"""
