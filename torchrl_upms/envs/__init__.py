"""Environments and their privileged teachers."""
