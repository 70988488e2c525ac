# Cold process model: ER4043 at 160 ipm, each bead deposited on a cold part (docs/process.md, control law).
# The lab's hand-picked fit of shared/data/rpi_bent_tube/cold_calibration.csv; `arcloop fit` on that
# file rejects rows 0 and 17 by itself and lands within one standard error (a = -0.487 +- 0.035,
# b = 1.680 +- 0.086). At 9.2 mm/s it gives 1.86 mm, at 15 mm/s 1.486 mm.
name: er4043_160ipm_cold
wire: ER4043
feed_ipm: 160
a: -0.4619
b: 1.647
v_min_mm_s: 3.0     # the lab's closed-loop speed bounds (3..17 mm/s)
v_max_mm_s: 17.0
source: "RPI WAAM cell cold calibration (jmarcotte227/Welding_Motoman vel_height.csv), lab's fit"
