"""Experiments built from Scenarios: the thesis's validation tests, studies, reports."""
