# A real cell: copy this file, fill in your addresses, then `arcloop cell check --cell THIS.yaml`
# (docs/real-cell.md walks through it). Every key: `arcloop config schema`; units in the key names.
# The stock interfaces: HSES for commands, jobs and the daemon's position poll; the A320 through Aravis.
cell: lab1                       # <cell> in every Zenoh key arcloop/<cell>/...; one name per cell
zenoh:
  # The daemon (arcloopd, on the cell PC) listens here; the supervisor and viewers connect.
  # Use the cell network's address of the cell PC, never 0.0.0.0 on a shared network.
  mode: peer
  listen: ["tls/192.168.255.10:7447"]
  connect: []
  multicast_scouting: false      # isolated cell: no UDP multicast discovery
  tls:                         # mutual TLS: arcloop cell keys --out config/keys --host 192.168.255.10
    ca_certificate: ../keys/ca.pem
    certificate: ../keys/{identity}.pem     # daemon, supervisor, twin or viewer
    private_key: ../keys/{identity}.key
controller:
  kind: dx200
  host: 192.168.255.1            # the DX200's address on the cell network (pendant: SYSTEM INFO > NETWORK)
  tool: 1                        # the torch's tool file number (///TOOL of every job): as taught on the pendant
  # hses: the High Speed Ethernet Server, a standard DX200 function (enable it in the controller's
  # maintenance mode: "HIGH SPEED ETHERNET SERVER" = USED). Commands and positions on UDP 10040, jobs on
  # UDP 10041; the daemon polls the positions of RB1, RB2 and ST1 at state_poll_hz.
  # ethernet: the port-80 Ethernet server + FTP + a MotoPlus application streaming the 34-word UDP
  # state packet to state_host:state_port (docs/dx200.md says what it must send).
  protocol: hses
  hses_port: 10040
  hses_file_port: 10041
  state_poll_hz: 200.0
  command_port: 80               # protocol ethernet only
  ftp_port: 21                   # protocol ethernet only
  ftp_user: ftp
  ftp_password: ""
  state_host: 192.168.255.10     # protocol ethernet: the cell PC address the MotoPlus stream is sent to
  state_port: 11000
  timeout_s: 1.0
urdf: urdf/cell.urdf             # measure your cell and regenerate it (tools/gen_urdf.py) before welding
camera:                          # FLIR A320 on the MA1440 flange
  width: 320
  height: 240
  # Your own calibration (OpenCV, on this camera and lens): these are the lab's.
  fx: 749.40
  fy: 751.47
  cx: 159.93
  cy: 146.52
  distortion: [-0.666, 21.50, 0.0124, 4.6e-5, -284.7]
  hand_eye_rotation: [[0, 1, 0], [-1, 0, 0], [0, 0, 1]]   # your hand-eye calibration
  hand_eye_translation_mm: [0, 0, 80]
  source:
    kind: genicam                # the A320 is a GigE Vision camera (Aravis)
    uri: 192.168.1.50            # the camera's IP address or its Aravis device id (arv-tool-0.8 lists them)
    pixel_format: Mono16         # raw radiometric counts
    fps: 30.0
    bit_depth: 16
    roi: []                      # the full 320x240 sensor
    packet_size: 0               # negotiated; 1500 on a network without jumbo frames
    timeout_s: 1.0
    rotation_deg: 0
    timestamp_offset_s: 0.0      # calibrate: `arcloop cell check` prints the offset it measures
safety:                          # docs/safety.md
  ctwd_nominal_mm: 15.0          # the contact-tip-to-work distance your torch is taught with
  ctwd_max_mm: 25.0              # further from the measured surface: the shielding gas no longer covers the weld
  ctwd_min_mm: 5.0               # closer: the torch may stub into the part
  stream_timeout_s: 2.0          # no joint state / frame for this long while a job runs: HOLD, servo off
  poll_s: 0.02
