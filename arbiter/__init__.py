"""The arbiter: pairs agents, drives imitation games and records the population measures."""
