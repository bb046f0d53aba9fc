"""Figures and reports drawn from written result files (never by re-running experiments)."""
