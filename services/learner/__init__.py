"""The learner service (see service.py)."""
