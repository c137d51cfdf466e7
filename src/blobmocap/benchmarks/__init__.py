"""Benchmarks that print figures (``blobmocap bench ...``), importable by the CLI.

* :mod:`~blobmocap.benchmarks.pipeline`: the live pipeline's throughput and latency on
  synthetic 640x480 sessions, with the peers side by side (``blobmocap bench pipeline``).
* :mod:`~blobmocap.benchmarks.peers`: 3-D fusion against aniposelib, the analytic IK
  against scipy's ``least_squares`` (also ``python -m blobmocap.benchmarks.peers``).

They sit above the runtime (they drive it) and below nothing but the CLI; no timing is
asserted anywhere in the test suite. The one-off studies of the method stay in ``bench/``.
"""
