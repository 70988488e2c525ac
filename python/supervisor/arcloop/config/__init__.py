"""arcloop.config."""
