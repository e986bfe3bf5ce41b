"""Gateware of the receive path: Amaranth components that count clock cycles and know nothing of the host."""
