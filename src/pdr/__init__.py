"""pdr package."""
