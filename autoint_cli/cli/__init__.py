"""Thin command-line entry points: each module wires a library function to flags."""
