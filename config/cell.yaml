# The cell config: one file per cell. `arcloop config schema` lists every key with its
# meaning; both the supervisor and the daemon validate it with the same schema.
cell: twin                     # <cell> in every Zenoh key arcloop/<cell>/...
zenoh:
  mode: peer
  listen: ["tcp/127.0.0.1:7447"]   # the daemon listens here; other peers connect
  connect: []
  multicast_scouting: false    # isolated cell: no UDP multicast discovery
controller:
  kind: twin                   # twin: the supervisor starts the DX200 emulator; dx200: a real controller
  host: 127.0.0.1
  command_port: 80
  ftp_port: 21
  ftp_user: ftp
  ftp_password: ""
  state_host: 127.0.0.1
  state_port: 11000
  timeout_s: 5.0
urdf: urdf/cell.urdf
