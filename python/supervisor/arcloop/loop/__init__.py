"""arcloop.loop."""
