"""rins-bench: test-bench controller for rotating FOG inertial navigation systems."""

__version__ = "0.1.0"
