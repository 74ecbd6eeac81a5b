"""Rollout workers and the central learner over Zenoh (docs/protocol.md), and a local launcher.

- `python -m workers.learner --config run.json --listen tcp/0.0.0.0:7447`: the learner node.
- `python -m workers.rollout --connect tcp/HOST:7447`: a rollout worker, on any machine.
- `workers.launcher.LocalCluster`: both, as spawned local processes.
"""
