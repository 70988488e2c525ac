"""arcloop.dx200."""
