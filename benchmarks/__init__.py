"""Benchmarks: scripts run as ``python benchmarks/NAME.py``; importable (``benchmarks.fidelity``) for tests."""
