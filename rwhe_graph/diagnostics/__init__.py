"""Diagnostics: metrics, convention checks, observability and outliers."""
