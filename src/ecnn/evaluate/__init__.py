"""Evaluation: metrics with intervals, accuracy tables, figures."""
