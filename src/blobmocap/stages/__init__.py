"""The pure per-frame stages of METHOD.md §1: capture, track2d, fuse3d, pose."""
