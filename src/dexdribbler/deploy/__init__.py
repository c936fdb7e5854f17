"""Deployment: the real-time runtime (policy, ball observer, safety layer, log) and its robots."""
