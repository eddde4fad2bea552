"""Thin command-line front ends: each exposes ``main(argv=None) -> int``."""
