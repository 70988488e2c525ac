# Hot process model: ER4043 at 160 ipm, fit on a part built with no cooling pause
# (docs/process.md, control law). At 5 mm/s it gives 1.859 mm, at 9.15 mm/s 1.486 mm.
name: er4043_160ipm_hot
wire: ER4043
feed_ipm: 160
a: -0.3700
b: 1.215
v_min_mm_s: 3.0     # the lab's closed-loop speed bounds (3..17 mm/s)
v_max_mm_s: 17.0
source: "RPI WAAM cell: fit on a bent tube built with no cooling pause (docs/process.md, control law)"
# The moves around every layer's weld (docs/config.md, process models): the torch comes down the torch
# axis from approach_height_mm above the first point at approach_speed_mm_s (arc off), welds, and goes
# back up as far above the last point. interpass: the pause before each layer after the first.
sequence:
  approach_height_mm: 30.0
  approach_speed_mm_s: 20.0
  interpass:
    rule: fixed       # fixed: only dwell_s (a TIMER in the job); ir: also wait for the IR reading
    dwell_s: 0.0      # the hot model's part was built with no cooling pause
    # ir_threshold_counts: ...    # rule ir (required there): start the layer below this IR reading (raw counts)
    ir_check_s: 5.0   # rule ir: time between two readings (s)
    ir_max_wait_s: 600.0  # rule ir: longest wait before the build pauses (s)
# The IR measurement reads the arc start/stop seam high (measured minus true height, on the layer's first
# and last segment in travel order); arcloop's controller takes it out of the heights it steers on
# (docs/control.md, seam bias). On your cell: a laser scan of a finished part against its last IR heights.
seam_bias:
  arc_start_mm: 0.584
  arc_stop_mm: 1.757
  source: "RPI WAAM cell: fitted on the three bent-tube builds by arcloop twin calibrate (config/twin/plant.yaml, measurement start_bias_mm / stop_bias_mm)"
