"""The evaluator service and its client (see service.py and client.py)."""
