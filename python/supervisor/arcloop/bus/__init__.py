"""arcloop.bus."""
