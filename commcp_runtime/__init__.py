"""commcp_runtime package."""
