"""Operator side: mission files, the mission runner and the one-command demo."""
