"""The RCGrasp tasks (registered with ManiSkill on import)."""
