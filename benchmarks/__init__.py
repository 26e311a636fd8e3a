"""Benchmarks: each module defines NAME, DESCRIPTION and run(quick: bool) -> dict of figures."""
