"""Benchmarks: measured figures next to the reference system's (see benchmarks/README.md)."""
