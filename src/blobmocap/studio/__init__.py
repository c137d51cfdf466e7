"""The synthetic multi-camera studio: renders a clothed subject driven by real mocap."""
