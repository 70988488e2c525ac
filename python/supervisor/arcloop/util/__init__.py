"""arcloop.util."""
