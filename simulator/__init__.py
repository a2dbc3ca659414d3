"""Simulator side: Gymnasium env, trainer, evaluation, and the ComEd-compatible API."""
