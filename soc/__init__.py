"""Register map, bus slave, measurement RAM and the soft-CPU model (the layer between gateware and software)."""
