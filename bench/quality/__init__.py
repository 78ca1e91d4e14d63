"""Quality evaluation of libcgp against the paper's comparisons (issue 8), on real faces with known edits.

Run with ``make quality`` (or ``.venv/bin/python -m bench.quality``). Modules:
  data       ground-truth rigs (ICT face, facecap head) with markers by cgp.place_markers and weight tracks
  styles     editing styles defined on the rig weights (sadder, exaggerate-while-open, brows-with-jaw, ...)
  metrics    error measures (held-out RMSE, relative RMSE, lip gap, leakage, jitter, rig-plausibility)
  no_edit, keyframe, ikemoto, global_ica, spacetime, libcgp_method   the methods compared (one module each)
  run        the experiments; report   quality.md and the PNG plots
"""
