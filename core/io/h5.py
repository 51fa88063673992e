"""Opening HDF5 inputs and finding their datasets safely.

A user's HDF5 file can hold, where a dataset is expected, a group, a soft link that
leads nowhere, or an external link to another file (which HDF5 would open behind the
user's back, or fail on with its own message).  :func:`h5_dataset` accepts only a
dataset stored in the file itself (directly or through a soft link inside the file)
and raises :class:`InputError` for everything else.
"""

from __future__ import annotations

import os

import numpy as np

from core.io.errors import InputError


def open_h5(path: str | os.PathLike, need: str):
    """Open ``path`` read-only; ``need`` says what the file must hold (for the message)."""
    import h5py
    spath = str(path)
    if not os.path.isfile(spath):
        raise InputError(f"file not found; {need} is needed", spath)
    try:
        return h5py.File(spath, "r")
    except (OSError, ValueError) as exc:
        raise InputError(f"not a readable HDF5 file ({' '.join(str(exc).split())}); {need} is "
                         "needed", spath) from None


def h5_dataset(f, name: str, path: str, need: str):
    """The dataset ``name`` of the open file ``f``, or :class:`InputError` naming ``path``
    when it is missing, a group, a dangling soft link or an external link."""
    import h5py
    try:
        link = f.get(name, getlink=True)
    except (KeyError, OSError, ValueError, RuntimeError):
        link = None
    if link is None:
        raise InputError(f"no dataset {name!r}; {need} is needed", path)
    if isinstance(link, h5py.ExternalLink):
        raise InputError(f"{name!r} is an external link to {link.filename}:{link.path}; links to "
                         f"other files are not followed, store {need} in the file itself", path)
    try:
        obj = f.get(name)
    except (KeyError, OSError, ValueError, RuntimeError):
        obj = None
    if obj is None:
        target = link.path if isinstance(link, h5py.SoftLink) else name
        raise InputError(f"{name!r} is a soft link to {target!r}, which does not exist; "
                         f"{need} is needed", path)
    if not isinstance(obj, h5py.Dataset):
        raise InputError(f"{name!r} is a {type(obj).__name__.lower()}, not a dataset; {need} is "
                         "needed", path)
    return obj


def read_dataset(ds, path: str, sl=()) -> np.ndarray:
    """``ds[sl]`` as an array; an unreadable dataset (missing filter, corrupt chunk) is
    :class:`InputError`."""
    try:
        return np.asarray(ds[sl])
    except (OSError, ValueError, TypeError, RuntimeError) as exc:
        raise InputError(f"dataset {ds.name!r} cannot be read ({' '.join(str(exc).split())})",
                         path) from None
