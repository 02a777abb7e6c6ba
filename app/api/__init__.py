"""The REST API: one router module per resource, shared dependencies (auth, session lookup), error mapping, models."""
