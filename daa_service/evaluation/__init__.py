"""The closed-loop evaluation: encounter sets, fast-time flights of the service pipeline, metrics, plots."""
