"""Coefficient files and DSP-ready exports."""
