"""Motion files: a built Motion and its input poses as NPZ or JSON, and the loader.

Schema (format ``"jaxmotion.motion"``, version 2). Arrays, with ``*batch`` the motion's
batch shape (empty for one motion), m pairs, 2m segments, n = 2m+1 poses:

=====================  ==========================  =============================================
key                    shape                       meaning (as the :class:`Motion` attributes)
=====================  ==========================  =============================================
``quat_control``       (*batch, 2m, 3, 4)          Bézier control quaternions, scalar first
``numerator_control``  (*batch, 2m, 5, 3)          Bernstein coefficients of w_j (v = O + w/|q|^2)
``origins``            (*batch, 2m, 3)             O_j, the position of segment j's first pose
``rho1``, ``sigma0``,  (*batch, m)                 the pair parameters ρ1, σ0, σ2, λ1
``sigma2``, ``lam1``
``admissible``         (*batch, m) bool            all four parameters in PARAMETER_RANGE
``status``             (*batch, m) int             :class:`PairStatus` codes
``times``              (*batch, n)   (optional)    input timestamps, seconds
``positions``          (*batch, n, 3)   (optional) input positions C_j
``quaternions``        (*batch, n, 4)   (optional) input quaternions Q_j, scalar first
=====================  ==========================  =============================================

plus ``format`` and ``version``. NPZ stores the arrays as they are (dtype kept); JSON stores
nested lists of numbers in their shortest exact form (Python repr), so float64 round-trips exactly.
The tuning report of :func:`tune` is not stored. Version 1 files (written before segments
had origins: ``numerator_control`` in world coordinates, no ``origins``) are read with
origins zero, which is the same motion.
"""

from __future__ import annotations

import json
import os
import warnings
import zipfile
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._atomic import atomic_write
from ._formats import Poses
from ._motion import Motion
from ._precision import PrecisionWarning
from ._validate import check_motion

FORMAT = "jaxmotion.motion"
VERSION = 2
_READABLE = (1, 2)
_FIELDS = ("quat_control", "numerator_control", "origins", "rho1", "sigma0", "sigma2", "lam1", "admissible", "status")
_POSE_FIELDS = ("times", "positions", "quaternions")


class StoredMotion(NamedTuple):
    """What :func:`read_motion` returns: ``motion``, the :class:`Motion` (any batch shape
    ``*batch``, in the stored dtype), and ``poses``, its input :class:`Poses` (float64
    NumPy arrays ``times (*batch, n)``, ``positions (*batch, n, 3)``,
    ``quaternions (*batch, n, 4)`` scalar first), or None if not stored. A ``NamedTuple``:
    ``motion, poses = jaxmotion.read_motion(path)``."""

    motion: Motion
    poses: Poses | None


def _kind(path) -> str:
    ext = os.path.splitext(os.fspath(path))[1].lower()
    if ext not in (".npz", ".json"):
        raise ValueError(f"{path}: expected a file name ending in .npz or .json, got {ext or 'no extension'!r}")
    return ext[1:]


def write_motion(path: str | os.PathLike, motion: Motion, poses: Poses | None = None) -> None:
    """Write ``motion`` (any batch shape) and optionally its input ``poses`` to ``path``
    (``.npz`` or ``.json``, chosen by the extension), atomically (the file appears complete
    or not at all).

    The file holds the motion's arrays under their attribute names (``quat_control``,
    ``numerator_control``, ``origins``, ``rho1``, ``sigma0``, ``sigma2``, ``lam1``,
    ``admissible``, ``status``), with ``poses`` also ``times (*batch, n)``, ``positions
    (*batch, n, 3)`` and ``quaternions (*batch, n, 4)`` (scalar first, n = 2m+1), and
    ``format = "jaxmotion.motion"``, ``version = 2`` (docs/guides/files.md). NPZ keeps the dtypes;
    JSON writes each number in its shortest exact form and records the dtype. The tuning
    report is not stored.

    Raises:
        TypeError: if ``motion`` is not a :class:`Motion`.
        ValueError: if ``path`` does not end in ``.npz`` or ``.json``; if an array of
            ``motion`` or ``poses`` spans several processes (``jax.distributed``: gather it
            first); if a field of ``poses`` does not have the shape above for the motion's
            batch shape and n; for JSON, if an array holds NaN or inf (a
            ``NONFINITE_INPUT`` pair; naming the key and index; NPZ stores them).
        OSError: if the file cannot be created in its directory.
    """
    kind = _kind(path)
    check_motion(motion)
    _check_local(motion, "motion")
    arrays = {name: np.asarray(getattr(motion, name)) for name in _FIELDS}
    if poses is not None:
        _check_local(poses, "poses")
        n = motion.num_segments + 1
        for name in _POSE_FIELDS:
            value = np.asarray(getattr(poses, name))
            trailing = {"times": (), "positions": (3,), "quaternions": (4,)}[name]
            if value.shape != motion.batch_shape + (n,) + trailing:
                raise ValueError(f"poses.{name}: expected shape {motion.batch_shape + (n,) + trailing} "
                                 f"for a motion of {n} poses, got {value.shape}")
            arrays[name] = value
    if kind == "npz":
        with atomic_write(path, "wb") as fh:
            np.savez(fh, format=np.asarray(FORMAT), version=np.asarray(VERSION), **arrays)
    else:
        for name, value in arrays.items():  # JSON has no NaN or inf: name the first, before any file is made
            if value.dtype.kind == "f" and not np.isfinite(value).all():
                index = tuple(int(i) for i in np.argwhere(~np.isfinite(value))[0])
                raise ValueError(f"{path}: key {name!r}: {value[index]} at index {index} (a NONFINITE_INPUT pair?) "
                                 "cannot be written to JSON; write .npz, which stores it")
        doc = {"format": FORMAT, "version": VERSION, "dtype": str(arrays["quat_control"].dtype)}
        doc.update({k: v.tolist() for k, v in arrays.items()})
        text = json.dumps(doc, allow_nan=False, separators=(",", ":"))
        with atomic_write(path, "w") as fh:
            fh.write(text)


def _check_local(tree, name: str) -> None:
    """ValueError naming ``name`` if an array of ``tree`` spans several processes
    (``jax.distributed``): this process cannot read it whole, and one file per process
    would hold only part of it."""
    for leaf in jax.tree_util.tree_leaves(tree):
        if isinstance(leaf, jax.Array) and not leaf.is_fully_addressable:
            raise ValueError(f"{name}: its arrays span several processes (jax.distributed); gather them first, "
                             f"e.g. jax.experimental.multihost_utils.process_allgather({name}, tiled=True), and "
                             "write the file on one process")


def read_motion(path: str | os.PathLike) -> StoredMotion:
    """Read a file of :func:`write_motion` and rebuild the :class:`Motion` in the dtype
    stored (JSON: the ``dtype`` recorded). A float64 file read while ``jax_enable_x64`` is
    off comes back in float32 (JAX's only float then) with a :class:`PrecisionWarning`.
    ``status`` is read as int8, ``admissible`` as bool, the poses (if stored) as float64.
    Returns a :class:`StoredMotion` ``(motion, poses)``, the motion without a tuning
    report.

    Raises:
        ValueError: naming the file, if ``path`` does not end in ``.npz`` or ``.json``, is
            not a readable NPZ archive or valid JSON (a JSON object), has another
            ``format`` or ``version`` than ``"jaxmotion.motion"``, 2 or 1, lacks one of
            the motion's keys, or holds a key that is not an array of numbers or does not have
            the schema's shape (``quat_control (*batch, 2m, 3, 4)`` and the others to
            match; docs/guides/files.md).
        OSError: if the file cannot be opened (``FileNotFoundError``, ...).

    Warns:
        PrecisionWarning: for a float64 file read while ``jax_enable_x64`` is off.
    """
    kind = _kind(path)
    if kind == "npz":
        try:
            with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as npz:  # np.load(path) leaks the
                data = {k: npz[k] for k in npz.files}  # handle when the archive is broken
        except (ValueError, TypeError, EOFError, zipfile.BadZipFile) as err:  # not an NPZ archive (TypeError: a
            # single .npy array), or a truncated one
            raise ValueError(f"{path}: not a readable .npz motion file ({type(err).__name__}: {err})") from None
        data = {k: (v.item() if v.ndim == 0 else v) for k, v in data.items()}
        dtype = data["quat_control"].dtype if "quat_control" in data else np.float64
    else:
        try:
            with open(path, encoding="utf-8") as fh:
                data = json.load(fh)
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}: not valid JSON ({err})") from None
        if not isinstance(data, dict):
            raise ValueError(f"{path}: expected a JSON object with the keys of the jaxmotion motion schema")
        try:
            dtype = np.dtype(data.get("dtype", "float64"))
        except TypeError:
            raise ValueError(f"{path}: key 'dtype': expected a float dtype name, got {data.get('dtype')!r}") from None
        if dtype.kind != "f":
            raise ValueError(f"{path}: key 'dtype': expected a float dtype name, got {data.get('dtype')!r}")
    if data.get("format") != FORMAT:
        raise ValueError(f"{path}: expected format {FORMAT!r}, got {data.get('format')!r}")
    try:
        version = int(data.get("version", -1))
    except (TypeError, ValueError):
        version = None
    if version not in _READABLE:
        raise ValueError(f"{path}: expected schema version {VERSION} (or {', '.join(map(str, _READABLE[:-1]))}), "
                         f"got {data.get('version')!r}")
    missing = [k for k in _FIELDS if k not in data and not (version == 1 and k == "origins")]
    if missing:
        raise ValueError(f"{path}: missing key(s) {', '.join(missing)}")

    def arr(name, dt):
        try:
            return np.asarray(data[name], dtype=dt)
        except (TypeError, ValueError):
            raise ValueError(f"{path}: key {name!r}: expected an array of numbers") from None

    qc = arr("quat_control", dtype)
    if qc.ndim < 3 or qc.shape[-2:] != (3, 4) or qc.shape[-3] % 2:
        raise ValueError(f"{path}: key 'quat_control': expected shape (..., 2m, 3, 4), got {qc.shape}")
    batch, segs = qc.shape[:-3], qc.shape[-3]
    if version == 1:  # world numerators: origins zero
        data = {**data, "origins": np.zeros(batch + (segs, 3), dtype)}
    expected = {"numerator_control": batch + (segs, 5, 3), "origins": batch + (segs, 3),
                **{k: batch + (segs // 2,) for k in _FIELDS[3:]}}
    fields = {"quat_control": qc}
    for name, shape in expected.items():
        dt = bool if name == "admissible" else (np.int8 if name == "status" else dtype)
        value = arr(name, dt)
        if value.shape != shape:
            raise ValueError(f"{path}: key {name!r}: expected shape {shape}, got {value.shape}")
        fields[name] = value
    if dtype == np.float64 and not jax.config.jax_enable_x64:
        warnings.warn(f"{path}: stored in float64, read as float32 because jax_enable_x64 is off "
                      "(jax.config.update('jax_enable_x64', True) keeps float64)", PrecisionWarning, stacklevel=2)
    motion = Motion(**{k: jnp.asarray(v) for k, v in fields.items()})
    poses = None
    if all(k in data for k in _POSE_FIELDS):
        pose = {k: arr(k, np.float64) for k in _POSE_FIELDS}
        for name, trailing in (("times", ()), ("positions", (3,)), ("quaternions", (4,))):
            if pose[name].shape != batch + (segs + 1,) + trailing:
                raise ValueError(f"{path}: key {name!r}: expected shape {batch + (segs + 1,) + trailing}, "
                                 f"got {pose[name].shape}")
        poses = Poses(**pose)
    return StoredMotion(motion, poses)
