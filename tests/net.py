"""Loopback endpoints for tests that open Zenoh sessions."""

from ms_rcgrasp.transport import free_loopback_endpoint as free_endpoint  # noqa: F401
