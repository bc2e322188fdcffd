"""Files in and out: TOML settings, atomic writes, figures and the folder of a run.

Layer 4 of flexarm (``docs/architecture.md``): it imports :mod:`flexarm.sim` (for the
result it plots and writes) and nothing above it.
"""
