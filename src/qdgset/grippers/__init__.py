"""Gripper models and their frames (DESIGN §2)."""
