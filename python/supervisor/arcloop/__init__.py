"""arcloop: closed-loop cell controller for robotic WAAM with angled layers.

The supervisor (CLI, layer sequencer, INFORM jobs, DX200 client, build store, twin,
reports); ``arcloop.core`` is the C++ core's Python face.
"""
__version__ = "0.1.0"
