"""What to call a recording that is a file object rather than a path, in messages about it.

The recorder and the reader take either a path or a binary file object (an open file, an
`io.BytesIO`, a `gzip.GzipFile`); errors and truncation reports name the file, so a file object
is named by its `name` when it has a file name, else by its type ("<BytesIO>").
"""

from __future__ import annotations


def stream_name(file: object) -> str:
    name = getattr(file, "name", None)
    if isinstance(name, str) and name:
        return name
    if isinstance(name, int):  # opened on a descriptor
        return f"<file descriptor {name}>"
    return f"<{type(file).__name__}>"
