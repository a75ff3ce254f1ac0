"""The thesis's devices seen from the host: commissioning a Zaber chain (``zaber``) and the chain's
emulator served on a TCP port (``zaber_emulator``). The byte protocols are the firmware's own
(``cmmfw.devices``): one implementation for the controller's drivers and for the host."""
