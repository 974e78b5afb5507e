"""bernstein package."""
