# The cell config: one file per cell. `arcloop config schema` lists every key with its
# meaning; both the supervisor and the daemon validate it with the same schema.
cell: twin                     # <cell> in every Zenoh key arcloop/<cell>/...
zenoh:
  mode: peer
  listen: ["tls/127.0.0.1:7447"]   # the daemon listens here; other peers connect
  connect: []
  multicast_scouting: false    # isolated cell: no UDP multicast discovery
  tls:                         # mutual TLS: arcloop cell keys --out config/keys
    ca_certificate: keys/ca.pem
    certificate: keys/{identity}.pem     # daemon, supervisor, twin or viewer
    private_key: keys/{identity}.key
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
camera:                        # FLIR A320 on the MA1440 flange (docs/flame.md)
  width: 320                   # sensor pixels, native orientation
  height: 240
  # The lab's OpenCV calibration (docs/process.md, camera). The lab's live service used
  # fx 724.708, fy 722.781, cx 177.986, cy 137.794 without undistortion.
  fx: 749.40
  fy: 751.47
  cx: 159.93
  cy: 146.52
  distortion: [-0.666, 21.50, 0.0124, 4.6e-5, -284.7]   # k1 k2 p1 p2 k3; folds at ~205 px from (cx, cy)
  # Hand-eye X_FC: optical axis along the flange z, image down along the flange x, 80 mm out of
  # the flange (the URDF's camera link). With the MA1440 at about (0.48, 0.50, -1.24, 0, 1.48, 0) rad
  # the camera sits 500 mm from the arc, looking 15 deg down at it (docs/flame.md).
  hand_eye_rotation: [[0, 1, 0], [-1, 0, 0], [0, 0, 1]]
  hand_eye_translation_mm: [0, 0, 80]
  source:
    kind: twin                 # twin | files | device | gstreamer
    uri: ""
    fps: 30.0
    idle_fps: 1.0              # while no layer is armed (interpass waits): the daemon asks the camera for this
    bit_depth: 16              # raw counts
    rotation_deg: 0            # the lab's recorded frames were rotated 90
    timestamp_offset_s: 0.0
