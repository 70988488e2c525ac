"""arcloop.twin.dx200."""
