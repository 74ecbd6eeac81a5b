"""Orchestrator (issue 6)."""
