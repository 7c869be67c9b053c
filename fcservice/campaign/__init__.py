"""Monte Carlo robustness campaigns: batched runs (`flight`), campaign files, Dask engine, results."""
