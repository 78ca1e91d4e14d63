"""JSON parsing with a nesting limit, for every JSON libcgp reads from files and requests (layouts, styles'
metadata, constraints, drags, blendshape mappings, studio messages).

Python's json module recurses once per nesting level, so a file of 100 000 '[' ends in a RecursionError
(a traceback, not a message). `loads` measures the nesting first and refuses a document deeper than
MAX_JSON_DEPTH with a json.JSONDecodeError (a ValueError), which every caller already reports as malformed
JSON naming the file. libcgp's own documents nest at most 4 levels.
"""

from __future__ import annotations

import json
import re

import numpy as np

#: The deepest nesting of objects and arrays accepted in a JSON document.
MAX_JSON_DEPTH = 64

_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.S)


def depth(text: str) -> tuple[int, int]:
    """(the deepest nesting of [ and { outside strings, the offset in `text` where it is first reached)."""
    blank = _STRING.sub(lambda m: '"' + " " * (len(m.group()) - 2) + '"', text)  # offsets kept
    b = np.frombuffer(blank.encode("utf-32-le", "surrogatepass"), dtype=np.uint32)
    if b.size == 0:
        return 0, 0
    step = (b == ord("[")).astype(np.int32) + (b == ord("{")) - (b == ord("]")) - (b == ord("}"))
    level = np.cumsum(step)
    k = int(np.argmax(level))
    return max(int(level[k]), 0), k


def loads(text, max_depth: int = MAX_JSON_DEPTH, **kwargs):
    """json.loads (`kwargs` passed on, e.g. object_pairs_hook), refusing a document nested deeper than
    `max_depth` (json.JSONDecodeError)."""
    if isinstance(text, (bytes, bytearray)):
        text = bytes(text).decode("utf-8")
    d, at = depth(text)
    if d > max_depth:
        raise json.JSONDecodeError(f"nested {d} levels deep, more than the {max_depth} accepted", text,
                                   at)
    return json.loads(text, **kwargs)
