"""ComEd Hourly Pricing: the HTTP client, the wire formats and the historical fetch."""
