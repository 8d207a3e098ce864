"""Benchmarks (`make bench`, `python -m benchmarks.NAME`): BLAS with one thread unless the user set
it, as on the command line (epsrig.cli.single_threaded_blas; the studies' Dask workers inherit it)."""

from epsrig.cli import single_threaded_blas

single_threaded_blas()
