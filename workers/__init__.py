"""Rollout workers (issue 5)."""
