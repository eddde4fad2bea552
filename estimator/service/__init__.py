"""The estimation service: ``tension-server``, an HTTP API and a web page."""
