"""The DX200 controller emulator (the twin's robot), one concern per module:

- :mod:`.emulator`: :class:`~.emulator.Dx200Emulator`, which wires the pieces below (its CLI is
  ``arcloop twin dx200``);
- :mod:`.jobs`: the JOB folder (put / get / list / delete, validated); :mod:`.ftp`: the FTP server over it;
- :mod:`.command_server`: the port-80 protocol; :mod:`.commands`: what each command does;
- :mod:`.interpreter`: runs a job over controller time; :mod:`.motion`: step timing and joints;
  :mod:`.kinematics`: TCP lengths and TCP-linear moves from ``arcloop.core``;
- :mod:`.controller`: the controller's state; :mod:`.state_stream`: its clock and the UDP state stream;
- :mod:`.events`: what listeners in the same process get (arc, segment, progress, snapshot).
"""
