"""`python -m bench.quality` runs every experiment and writes bench/results/quality*; with `--report-only` it
rewrites quality.md and the PNGs from the last run's bench/results/quality.json without re-running."""
import json
import sys

from .run import RESULTS, main

if "--report-only" in sys.argv[1:]:
    from . import report
    print(report.write(json.loads((RESULTS / "quality.json").read_text()), RESULTS))
else:
    main()
