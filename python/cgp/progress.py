"""The terminal progress bar of the CLI, the demo and batch runs: tqdm when it is installed and stderr is a
terminal, nothing otherwise (the work then runs silently). Its own module so that the commands share it
without importing one another (demo used to import it from cli, which imports demo)."""

from __future__ import annotations

import sys


def _tqdm():
    try:
        from tqdm import tqdm  # optional: imported only when a bar is drawn
    except ImportError:
        return None
    return tqdm


def progress_bar(desc: str, quiet: bool = False, unit: str = "frame"):
    """A progress(done, total) callback drawing a tqdm bar on a terminal; None when quiet, when stderr is
    not a terminal or without tqdm."""
    tqdm = None if quiet or not sys.stderr.isatty() else _tqdm()
    if tqdm is None:
        return None
    state = {}

    def update(done, total):
        bar = state.get("bar")
        if bar is None:
            bar = state["bar"] = tqdm(total=total, desc=desc, leave=False, unit=unit)
        bar.update(done - bar.n)
        if done >= total:
            bar.close()
    return update


def counting_bar(total: int, desc: str, unit: str, enabled: bool = True):
    """A tqdm bar over `total` items advanced by bar.update(1) (batch: takes as they finish), or None when
    disabled or without tqdm; tqdm hides it when stderr is not a terminal (disable=None)."""
    tqdm = _tqdm() if enabled else None
    return None if tqdm is None else tqdm(total=total, unit=unit, desc=desc, disable=None, leave=False)


def sub_progress(progress, start: float, end: float):
    """progress(fraction) for one stage of a longer call: the stage's fractions 0..1 reported as
    start..end of the whole (None when progress is None). What progress returns is passed back, so a true
    return still cancels the stage."""
    if progress is None:
        return None
    if not (0.0 <= start <= end <= 1.0):
        raise ValueError(f"sub_progress: need 0 <= start <= end <= 1, got {start}, {end}")
    return lambda fraction: progress(start + (end - start) * fraction)


def fraction_to_bar(bar, total: int):
    """progress(fraction) driving a progress_bar callback bar(done, total) (None when bar is None): the
    one adapter from the library's fractions to the CLI's frame counts."""
    if bar is None:
        return None

    def update(fraction):
        bar(int(round(fraction * total)), total)
    return update
