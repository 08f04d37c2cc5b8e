"""Experiments kept apart from the library: paper reproductions, sweeps and plots."""
