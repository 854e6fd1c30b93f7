"""shadowmatch."""
