"""The package version: one number for the wheel, the model files and the C headers."""

__version__ = "0.2.0"
