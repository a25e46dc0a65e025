"""Simulated users, experiment runs and the demo."""
