"""Headless teleoperation: a Zenoh-fed client with continuous Jacobian IK and MCAP demo recording."""
