"""Checkpoint and run files of a tuning, written atomically so that SIGKILL never corrupts them.

Layout of an output folder ``<out>``::

    <out>/checkpoints/<ctype>_run<r>.json   after every iteration: the optimiser's state_dict()
                                            plus the run's identity (see ``checkpoint_doc``)
    <out>/runs/<ctype>_run<r>.json          when the run is complete: its final record
    <out>/results.json, table1.csv, runs.csv, convergence.csv   (fo_tuner.results)

Every file is written to a temporary file in the same folder and moved into place with
``os.replace``, so a reader (or a resumed tuning) sees either the previous or the new content,
never a partial one, whenever the writing process dies (SIGKILL included: the kernel keeps the
written pages). Per-iteration checkpoints are not fsync'ed (an fsync costs about 10 ms here, more
than an iteration's bookkeeping); run files and results are. After an operating-system crash a
checkpoint may therefore be empty or stale: an unreadable checkpoint is ignored (with a warning)
and that run starts again from its seed, which still gives the same result. Floats go through ``repr`` (exact round trip); non-finite floats
are stored as ``{"__float__": "inf"}`` so the files are strict JSON.

A run is identified by ``run_key`` (a hash of every setting that changes its result: optimiser,
population, iterations, objective, seed, episode spec, controller type, run index); a resumed
tuning only reuses files whose key matches and refuses (``CheckpointMismatch``) otherwise.
"""
from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "CHECKPOINT_FORMAT", "RUN_FORMAT", "CheckpointMismatch", "to_jsonable", "from_jsonable",
    "dumps", "atomic_write_json", "atomic_write_text", "read_json", "checkpoint_path",
    "run_path", "run_key",
]

CHECKPOINT_FORMAT = "fo_tuner.checkpoint/1"
RUN_FORMAT = "fo_tuner.run/1"


class CheckpointMismatch(RuntimeError):
    """An output folder holds files of a tuning made with different settings."""


def to_jsonable(obj: Any, typed_arrays: bool = False) -> Any:
    """JSON-native data that round-trips exactly: numpy scalars -> Python, non-finite floats ->
    ``{"__float__": "inf"}`` (strict JSON), numpy arrays -> lists, or with ``typed_arrays``
    ``{"__ndarray__": [...], "dtype": ..., "shape": [...]}`` (non-finite elements as the strings
    ``'inf'``, ``'-inf'``, ``'nan'``; the optimisers' state format).  Dicts already in that form
    pass through."""
    if isinstance(obj, dict):
        if "__ndarray__" in obj:
            return obj
        return {str(k): to_jsonable(v, typed_arrays) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v, typed_arrays) for v in obj]
    if isinstance(obj, np.ndarray):
        if not typed_arrays:
            return to_jsonable(obj.tolist())
        data = obj.ravel().tolist()
        if obj.dtype.kind == "f":
            for i in np.flatnonzero(~np.isfinite(obj.ravel())):
                data[i] = repr(float(data[i]))
        return {"__ndarray__": data, "dtype": obj.dtype.str, "shape": list(obj.shape)}
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item(), typed_arrays)
    if isinstance(obj, float) and not np.isfinite(obj):
        return {"__float__": repr(obj)}
    return obj


def from_jsonable(obj: Any, typed_arrays: bool = False) -> Any:
    """Inverse of :func:`to_jsonable`: float markers -> floats; typed arrays -> numpy arrays with
    ``typed_arrays``, else left as they are (plain lists stay lists either way)."""
    if isinstance(obj, dict):
        if "__float__" in obj and len(obj) == 1:
            return float(obj["__float__"])
        if "__ndarray__" in obj:
            if not typed_arrays:
                return obj
            dt = np.dtype(obj["dtype"])
            data = obj["__ndarray__"]
            if dt.kind == "f":
                data = [float(v) if isinstance(v, str) else v for v in data]
            return np.array(data, dtype=dt).reshape(obj["shape"])
        return {k: from_jsonable(v, typed_arrays) for k, v in obj.items()}
    if isinstance(obj, list):
        return [from_jsonable(v, typed_arrays) for v in obj]
    return obj


def dumps(obj: Any, indent=None) -> str:
    return json.dumps(to_jsonable(obj), allow_nan=False, indent=indent)


def atomic_write_text(path, text: str, durable: bool = True) -> None:
    """Write ``text`` to ``path`` atomically (temporary file + os.replace); ``durable`` adds an
    fsync of the data before the rename and of the folder after it."""
    path = os.fspath(path)
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-" + os.path.basename(path) + ".", dir=d)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
            if durable:
                fh.flush()
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    if durable:
        try:  # make the rename durable
            dfd = os.open(d, os.O_RDONLY)
            try:
                os.fsync(dfd)
            finally:
                os.close(dfd)
        except OSError:
            pass


def atomic_write_json(path, obj: Any, indent=None, durable: bool = True) -> None:
    """Write ``obj`` as strict JSON atomically (temporary file [+ fsync] + os.replace)."""
    atomic_write_text(path, dumps(obj, indent=indent), durable=durable)


def read_json(path) -> Any:
    with open(path) as fh:
        return from_jsonable(json.load(fh))


def checkpoint_path(out, ctype: str, run: int) -> Path:
    return Path(out) / "checkpoints" / f"{ctype}_run{int(run)}.json"


def run_path(out, ctype: str, run: int) -> Path:
    return Path(out) / "runs" / f"{ctype}_run{int(run)}.json"


def run_key(run_settings: dict, ctype: str, run: int) -> str:
    """Stable hash of what determines run ``run`` of ``ctype`` (see module docstring)."""
    doc = {"settings": run_settings, "ctype": ctype, "run": int(run)}
    return hashlib.sha256(json.dumps(to_jsonable(doc), sort_keys=True).encode()).hexdigest()[:20]
