"""The dribbling MDP: commands, gait clock, observations, rewards, terminations, the env."""
