"""Execution machinery that does not change results (worker processes, ...)."""
