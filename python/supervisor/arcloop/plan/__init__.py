"""arcloop.plan."""
