"""The router service (see service.py)."""
