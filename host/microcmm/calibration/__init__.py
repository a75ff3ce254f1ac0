"""Calibration: the thesis's parameter identification (ch. 6) and a full kinematic calibration.

``identify`` reproduces the thesis's procedures with a reference instrument (master CMM):
pivot paths from sphere and line fits, dead distances from reference tips, angles between
legs from line fits. ``kinematic`` identifies every geometric parameter at once by
Levenberg–Marquardt from reference poses and the machine's own readings, says which
parameters the poses cannot identify, and ``planning`` proposes poses that identify them all.
"""
