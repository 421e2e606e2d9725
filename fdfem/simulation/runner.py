"""``run_scene``: one scene from input to results folder.

The folder is written as ``DIR.partial`` and renamed when complete; on Ctrl-C a final
checkpoint and a summary marked ``"status": "interrupted"`` are written, so the run can
be continued with ``--restart``; a run that diverged keeps its output up to the last
good step (``"status": "diverged"``).  A scene without a mesh is DEM-only; a scene without
bodies has no fictitious domain.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from mpi4py import MPI

from fdfem.io.folder import ResultsFolder
from fdfem.io.plots import plot_series
from fdfem.io.summary import cost_report, write_json
from fdfem.io.tables import write_csv
from fdfem.scene.config import ConfigError
from fdfem.scene.schema import Scene
from fdfem.simulation.dem_only import DemSimulation
from fdfem.simulation.stepping import RunDiverged

__all__ = ["run_scene"]


def run_scene(scene: Scene, out: Path | str | None = None, *, overwrite: bool = False,
              progress: bool = True, checkpoint_every: int = 0, restart: Path | str | None = None,
              comm: MPI.Comm = MPI.COMM_WORLD) -> dict[str, Any]:
    """Run ``scene``; with ``out``, write summary.json, series.csv, fields, plots there.

    ``restart``: a results folder (or its checkpoint folder) to continue from.
    Returns the summary (the same dict on every rank).  The folder appears only when
    the run has finished, was interrupted with Ctrl-C (then with a checkpoint) or
    diverged: then it holds the output up to the last good step
    (summary ``"status": "diverged"``) and RunDiverged (a FloatingPointError) is raised
    on every rank.
    """
    folder = ResultsFolder(out, comm.rank, overwrite) if out is not None else None
    if folder is not None:
        _prepare(folder, comm)
    try:
        if scene.has_fluid:
            from fdfem.simulation.flow import Simulation     # dolfinx: only for a flow
            sim = Simulation(scene, comm)
        else:
            sim = DemSimulation(scene, comm)
        if restart is not None:
            sim.restore(_checkpoint_folder(Path(restart)))
        try:
            summary, diverged = sim.run(folder.path if folder else None, progress=progress,
                                        checkpoint_every=checkpoint_every), None
        except RunDiverged as err:       # keep the output up to the last good step
            summary, diverged = err.summary, err
        series = sim.series() if scene.has_fluid else {}
        body_series = sim.body_series() if scene.has_fluid else {}
        if folder is not None and not scene.has_fluid:
            sim.write(folder.path)
        if folder is not None and comm.rank == 0:
            _write_results(folder.path, scene, summary, series, body_series)
        if folder is not None:
            comm.barrier()
            folder.commit()
            comm.barrier()      # every rank returns only when the folder is in place
    except BaseException:
        if folder is not None:
            folder.abort()
        raise
    if diverged is not None:
        raise diverged
    return summary


def _prepare(folder: ResultsFolder, comm: MPI.Comm) -> None:
    """``folder.prepare()`` with its refusal on every rank (rank 0 makes the folder;
    collective)."""
    try:
        folder.prepare()
        error = None
    except ConfigError as err:
        error = str(err)
    error = comm.bcast(error, root=0)
    if error is not None:
        raise ConfigError(error)


def _checkpoint_folder(path: Path) -> Path:
    from fdfem.io.checkpoint import find_checkpoint
    found = find_checkpoint(path)
    if found is None:
        raise ConfigError(f"--restart {path}: no checkpoint there (run with --checkpoint-every N)")
    return found


def _write_results(path: Path, scene: Scene, summary: dict, series: dict[str, np.ndarray],
                   body_series: dict[str, np.ndarray]) -> None:
    """summary.json, series.csv, bodies.csv, report.txt and plots (rank 0)."""
    write_json(path / "summary.json", summary)
    if series and "t" in series and len(series["t"]):
        write_csv(path / "series.csv", series)
        if scene.output.plots:
            plot_series(path / "series.png", series["t"], series, title=scene.name)
    if body_series:
        write_csv(path / "bodies.csv", body_series)
    report = [f"fdfem run of scene '{scene.name}' on {summary['ranks']} rank(s): "
              f"{summary['status']}"]
    if "timings" in summary:
        report.append(cost_report(summary["timings"], summary["wall_time"], summary.get("steps", 0)))
    report.append("quantities:")
    report += [f"  {k} = {v}" for k, v in summary["quantities"].items()]
    (path / "report.txt").write_text("\n".join(report) + "\n")
