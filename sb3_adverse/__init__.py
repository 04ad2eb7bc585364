"""sb3-adverse."""
