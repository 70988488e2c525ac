"""The digital twin: the DX200 controller emulator (:mod:`.dx200_emulator`) and, added by the twin
work, the deposition plant and the IR camera renderer that run against it."""
