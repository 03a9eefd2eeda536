"""``python -m benchmarks``: the decode / triangulation benchmark (see ``benchmarks/bench_decode.py``)."""

import sys

from benchmarks.bench_decode import main

sys.exit(main())
