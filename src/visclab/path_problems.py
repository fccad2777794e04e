"""Why a path given on the command line is neither a file nor a folder, in words.

One wording for every command (``does not exist``, ``is a broken symlink``, ``is a
symlink loop``), so that a loop is never reported as a missing file.
"""

from __future__ import annotations

import errno
from pathlib import Path


def why_unusable(path: Path) -> str:
    """What is wrong with ``path``, which is neither a regular file nor a folder."""
    try:
        path.resolve(strict=True)
    except RuntimeError:  # Python 3.11 raises it for a loop
        return "is a symlink loop"
    except FileNotFoundError:
        return "is a broken symlink" if path.is_symlink() else "does not exist"
    except OSError as error:
        if error.errno == errno.ELOOP:
            return "is a symlink loop"
        return f"cannot be read ({error.strerror})"
    return "is not a regular file or folder"
