"""The digital twin: DX200 emulator, deposition plant, IR camera renderer."""
