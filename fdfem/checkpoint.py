"""Checkpoints: the complete state of a run, so that a restart continues exactly.

A checkpoint is a folder with one ``rank-R.npz`` per MPI rank and a ``meta.json``.
Each rank saves its local arrays as they are (dof values with ghosts, body states,
contact histories), so a restart needs the same scene and the same number of ranks —
it then continues to the same results as the uninterrupted run, to solver tolerance.

What is saved is found generically: every ``dolfinx.fem.Function`` attribute of the
fluid solver and of the forcing, every numpy-array attribute of the rigid bodies and
the DEM system (positions, quaternions, angular momenta, tangential-spring histories,
neighbour lists), and the plain numbers named in ``SCALARS``.  Writing is atomic: into
``NAME.tmp``, then renamed.
"""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from mpi4py import MPI

from .config import ConfigError

__all__ = ["save_checkpoint", "load_checkpoint", "object_state", "restore_object_state"]

SCALARS = ("t", "k", "wall", "step_count", "time", "steps_taken", "num_contacts", "rebuilds",
           "_placed")


def object_state(obj: Any, prefix: str) -> dict[str, np.ndarray]:
    """Arrays that make up ``obj``'s state: fem.Function values, numpy arrays, scalars."""
    try:
        from dolfinx import fem
        function_type: tuple = (fem.Function,)
    except ImportError:  # DEM-only runs need no dolfinx
        function_type = ()
    out: dict[str, np.ndarray] = {}
    for name, value in vars(obj).items():
        key = f"{prefix}.{name}"
        if function_type and isinstance(value, function_type):
            out[key] = value.x.array.copy()
        elif isinstance(value, np.ndarray) and value.dtype != object:
            out[key] = value.copy()
        elif name in SCALARS and isinstance(value, (int, float, bool, np.number)):
            out[key] = np.asarray(value)
    return out


def restore_object_state(obj: Any, prefix: str, state: Mapping[str, np.ndarray]) -> None:
    """Put arrays saved by :func:`object_state` back (in place where shapes match)."""
    try:
        from dolfinx import fem
        function_type: tuple = (fem.Function,)
    except ImportError:
        function_type = ()
    head = prefix + "."
    for key, saved in state.items():
        if not key.startswith(head):
            continue
        name = key[len(head):]
        current = getattr(obj, name, None)
        if function_type and isinstance(current, function_type):
            if current.x.array.shape != saved.shape:
                raise ConfigError(f"checkpoint field '{key}' does not fit this run "
                                  "(another mesh, degree or number of ranks?)")
            current.x.array[:] = saved
        elif isinstance(current, np.ndarray) and current.shape == saved.shape:
            current[...] = saved
        elif saved.ndim == 0:
            kind = type(current) if current is not None else float
            setattr(obj, name, kind(saved.item()) if kind in (int, float, bool) else saved.item())
        else:
            setattr(obj, name, saved.copy())


def save_checkpoint(folder: Path, comm: MPI.Comm, objects: Mapping[str, Any],
                    meta: Mapping[str, Any]) -> None:
    """Write the state of ``objects`` ({prefix: object}) and ``meta`` (collective)."""
    folder = Path(folder)
    tmp = folder.with_name(folder.name + ".tmp")
    if comm.rank == 0:
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
    comm.barrier()
    state: dict[str, np.ndarray] = {}
    for prefix, obj in objects.items():
        if obj is not None:
            state.update(object_state(obj, prefix))
    np.savez(tmp / f"rank-{comm.rank}.npz", **state)
    comm.barrier()
    if comm.rank == 0:
        (tmp / "meta.json").write_text(json.dumps({**meta, "ranks": comm.size}, indent=2))
        shutil.rmtree(folder, ignore_errors=True)
        os.replace(tmp, folder)
    comm.barrier()


def load_checkpoint(folder: Path, comm: MPI.Comm) -> tuple[dict[str, np.ndarray], dict]:
    """This rank's arrays and the metadata; ConfigError if missing or made on other ranks."""
    folder = Path(folder)
    meta_file = folder / "meta.json"
    if not meta_file.is_file():
        raise ConfigError(f"no checkpoint in '{folder}' (expected {meta_file})")
    meta = json.loads(meta_file.read_text())
    if meta.get("ranks") != comm.size:
        raise ConfigError(f"checkpoint '{folder}' was written by {meta.get('ranks')} ranks; "
                          f"restart it with mpirun -n {meta.get('ranks')}")
    with np.load(folder / f"rank-{comm.rank}.npz") as data:
        state = {k: data[k] for k in data.files}
    return state, meta
