"""blobmocap: real-time marker-less multi-camera motion capture (see shared METHOD.md)."""

__version__ = "0.1.0"
