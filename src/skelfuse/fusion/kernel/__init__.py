"""The compiled sequential core of fusion (numba): one module per stage of a tick."""
