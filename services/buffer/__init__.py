"""The buffer service (see service.py)."""
