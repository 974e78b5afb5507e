"""teb package."""
