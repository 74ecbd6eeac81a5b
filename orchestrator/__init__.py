"""The orchestrator: the paper's curriculum end to end (`rcgrasp train`, `rcgrasp eval`).

config.py (presets, stage thresholds, schedules), stages.py (the stage machine), pools.py
(initial states from learned policies), run.py (the phases, checkpoints, resume),
reporting.py (CSV, TensorBoard, plots, report), cli.py.
"""
