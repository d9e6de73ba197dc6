"""Where data comes from and goes: records, readers and writers, metrics, the orchard simulator.

The bottom of the package order: nothing here imports `mapping`, `slam`, `calibration` or
`navigation`.
"""

__version__ = "0.2.0"  # as pyproject.toml
