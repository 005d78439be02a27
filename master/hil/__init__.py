"""Hardware in the loop: wire protocol, transports, the hardware unit, the rig emulator."""
