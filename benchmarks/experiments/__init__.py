"""Reproducible coreset experiments: does selection help? (docs/experiments.md)."""
