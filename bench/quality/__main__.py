"""`python -m bench.quality` runs every experiment and writes bench/results/quality*; with `--report-only` it
rewrites quality.md and the PNGs from the last run's bench/results/quality.json without re-running; with
`--weight-space` it re-runs only the weight-space experiment (issue 15) on the three data sets and rewrites the
report with those rows in the last run's quality.json (`make quality-weights`); with `--weight-space-ideas` it
measures the weight-space alternatives not adopted (bench/quality/weight_space_ideas.py); with
`--weight-space-random-keys` it compares "auto" with and without the low-rank models on random key-frame sets
(bench/quality/weight_space_random_keys.py)."""
import json
import sys

from .run import RESULTS, main, main_weight_space

if "--report-only" in sys.argv[1:]:
    from . import report
    print(report.write(json.loads((RESULTS / "quality.json").read_text()), RESULTS))
elif "--weight-space-ideas" in sys.argv[1:]:
    import numpy as np

    from . import data, run, weight_space_ideas
    np.seterr(all="ignore")
    weight_space_ideas.main(data, run, RESULTS)
elif "--weight-space-random-keys" in sys.argv[1:]:
    import numpy as np

    from . import data, run, weight_space_random_keys
    np.seterr(all="ignore")
    weight_space_random_keys.main(data, run, RESULTS)
elif "--weight-space" in sys.argv[1:]:
    main_weight_space()
else:
    main()
