"""How stages chain: the night pipeline, the CLI, audits, capture and the dask runner."""
