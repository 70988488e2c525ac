"""arcloop.experiments."""
