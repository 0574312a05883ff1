"""Coreset selection: episode features, quality filter, greedy farthest-point permutation."""
