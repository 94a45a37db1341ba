"""Evaluation: per-episode and aggregate metrics, the paper's numbers, plots and the report."""
