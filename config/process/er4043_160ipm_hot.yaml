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
