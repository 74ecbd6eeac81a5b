"""Demonstration data: the recordings (`episodes`), the sets they form and their per-task
segments (`dataset`), their frames as start states (`starts`), and ManiSkill's format (`export`).
The learning code reads demos from here; `teleop/` records them."""
