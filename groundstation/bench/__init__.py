"""Benchmarks: the paper's tables (paper.py) and controller speed (speed.py)."""
