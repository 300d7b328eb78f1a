"""Benchmarks of evsafe: each module prints measured speeds and ratios (run from the repository
root as ``python -m benchmarks.<name>``; docs/benchmarks.md holds the measurements)."""
