"""The peer comparisons (fusion vs aniposelib, IK vs least_squares): see blobmocap.benchmarks.peers."""
import sys

from blobmocap.benchmarks.peers import main

if __name__ == "__main__":
    sys.exit(main())
