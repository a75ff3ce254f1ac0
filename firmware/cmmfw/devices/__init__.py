# Device drivers: the byte streams of the machine's own devices, decoded and encoded (the encoder is
# the devices' side, for the emulators the drivers are tested against). Pure Python: the unix port,
# a Pico and CPython run the same code.
