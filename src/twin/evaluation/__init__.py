"""Runs → scored results, wherever they execute: in this process, on a Dask cluster, over a load
set of cases."""
