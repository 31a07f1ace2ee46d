"""Scenario files: their schema and the catalogue of suites and scenarios sampled into trials."""
