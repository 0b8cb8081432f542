"""Learned and non-learned mesh representation methods (one module a file)."""
