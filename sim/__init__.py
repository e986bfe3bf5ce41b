"""Comparator waveforms: synthesis from physics, import of recorded logic-analyzer files, playback into the gateware."""
