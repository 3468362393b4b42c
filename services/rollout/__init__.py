"""The rollout service (see service.py)."""
