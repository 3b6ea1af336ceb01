"""drake_safety."""
