"""Benchmark suites (not part of the installed package): ``python -m benchmarks`` runs the decode suite."""

__all__: list[str] = []
