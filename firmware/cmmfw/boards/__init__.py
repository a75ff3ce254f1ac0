# Boards: what the controller needs from hardware (time, serial, steps, lasers, probe latch).
#
# A board provides: name, step_fm (3), travel_min/max (steps, 3), speed_max, accel_max
# (steps/s, steps/s^2), laser_period_us; ticks_us() (a monotonic integer), sleep_until(tick);
# serial_read() -> bytes, serial_write(data), serial_room(); step_positions() -> 3 ints,
# set_steps(targets), hold(), zero(axis), home_sensor(axis) -> bool; laser_frames() -> list of
# (frame index, tick, (3 raw codes)); probe_latch() -> (tick, steps, frame index) or None.
# temperatures() -> list of °C (None for a sensor without a reading), [] for none, read once a second;
# watchdog_start(ms), watchdog_feed() (every tick), watchdog_stop() (before the REPL mpremote asked
# for: the REPL must not be reset under it).
