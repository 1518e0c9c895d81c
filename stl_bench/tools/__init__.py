"""Scripts that produce committed reference data."""
