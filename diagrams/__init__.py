"""Diagram builders: the StarlETH station and the closed-loop simulation."""
