"""The digital twin: the DX200 controller emulator (:mod:`.dx200`, a package), the deposition plant
(:mod:`.plant`), the IR camera renderer (:mod:`.renderer`) and the twin cell that runs them together."""
