"""Experiments: the stream runner, the Monte Carlo study, real-data runs and their outputs."""
