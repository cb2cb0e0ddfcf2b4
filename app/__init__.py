"""CMP Lab: the web lab (FastAPI + viser) and the command line around the :mod:`cmp` library."""
