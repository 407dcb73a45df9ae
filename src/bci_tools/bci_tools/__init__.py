"""Topic tool, capturing subscriber and MCAP recorder for the graph's topics."""
