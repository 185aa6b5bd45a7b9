"""Test and benchmark support: servers and fixtures that are not part of the shipped package."""
