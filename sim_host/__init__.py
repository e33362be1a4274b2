"""sim_host package."""
