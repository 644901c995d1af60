"""ddouble: a real-time digital double that lets a legged robot feel the ground."""

__version__ = "0.1.0"
