"""Learning: the paper's recurrent policy, advantage estimation (PPO + GAIL land with issue 5)."""
