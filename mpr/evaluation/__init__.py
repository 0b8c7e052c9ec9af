"""Evaluation: retrieval, metrics, plots and reports (``mpr eval``)."""
