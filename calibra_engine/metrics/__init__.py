"""Metric kernels: pure functions over EpisodeBatch columns and offsets."""
