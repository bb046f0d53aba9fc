"""Experiments: pure compute functions that return plain data (no printing, no plotting)."""
