"""Optimisers: sub-problem 1 (collection) and sub-problem 2 (positioning)."""
