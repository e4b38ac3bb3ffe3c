"""Bit-true Python models of the gateware arithmetic."""
