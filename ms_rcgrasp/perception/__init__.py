"""The cup's pose from the depth camera, for the state's target entry and the teleop view.

`config` (no heavy imports), `cup_model` (the registration model), `estimator` (open3d
registration), `target` (the envs' perceived target). docs/perception.md describes the method.
"""
