# cmmfw: the microcmm controller firmware (MicroPython). It owns time: motion segments,
# laser sampling, the probe-trigger latch and safety. It does no kinematics.
BUILD = "0.1.0"
