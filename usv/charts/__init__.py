"""Charts the project generates itself."""
