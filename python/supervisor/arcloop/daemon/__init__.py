"""arcloop.daemon."""
