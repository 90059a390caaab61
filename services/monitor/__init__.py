"""Monitor service: records every key to MCAP and raises alerts on usv/monitor/alerts."""
