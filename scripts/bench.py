"""Benchmark of the batched solver (issue 5): throughput, byte model, copy bandwidth, kernel times.

Same as `shrinkwarp bench`; e.g. `python scripts/bench.py --radius 120 --samples 100 -o bench.json`.
"""

import sys

from shrinkwarp.bench import main

if __name__ == "__main__":
    sys.exit(main())
