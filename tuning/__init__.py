"""Gradient tuning of the emulator gains (see tuning.tune)."""
