"""What the benchmark scripts share: claiming a results folder without replacing anyone's run, running a grid
of runs in worker processes or as Ray tasks, and the "mean +- std over seeds" cells of their tables."""

from __future__ import annotations

import multiprocessing
import os
import shutil
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

#: The marker a run leaves in its results folder from its start to its end: a second run started at the same
#: time finds it and stops instead of writing into the same folder.
CLAIM = ".run-in-progress"


def claim_results_dir(out: Path, overwrite: bool, earlier: Iterable[str] = ("summary.md", "tensorboard")) -> None:
    """Make ``out`` this run's own: refuse (``SystemExit`` naming ``--out``) when it holds an earlier run's
    ``earlier`` entries and ``overwrite`` is False, or when another run holds it now; with ``overwrite`` the
    earlier entries are removed. The claim is an exclusive create, so two runs started together cannot both
    get it. :func:`release_results_dir` ends it."""
    out.mkdir(parents=True, exist_ok=True)
    try:
        fd = os.open(out / CLAIM, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    except FileExistsError:
        raise SystemExit(
            f"--out: {out} is being written by another run (or one that was interrupted: remove {out / CLAIM})"
        ) from None
    with os.fdopen(fd, "w") as file:
        file.write(f"pid {os.getpid()}\n")
    found = [name for name in earlier if (out / name).exists()]
    if found and not overwrite:
        (out / CLAIM).unlink()
        raise SystemExit(f"--out: {out} holds an earlier run ({', '.join(found)}); pass --overwrite to replace it")
    for name in found:
        path = out / name
        shutil.rmtree(path) if path.is_dir() else path.unlink()


def release_results_dir(out: Path) -> None:
    (out / CLAIM).unlink(missing_ok=True)


def mean_std(values: Sequence[float | None], digits: int = 1) -> str:
    """``"mean +- std"`` over the seeds that have a value, with ``digits`` decimals, ``"never"`` when none has one,
    and ``"(k of n seeds)"`` when only some have."""
    known = [v for v in values if v is not None and not np.isnan(v)]
    if not known:
        return "never"
    text = f"{np.mean(known):,.{digits}f} +- {np.std(known):,.{digits}f}"
    return text if len(known) == len(values) else f"{text} ({len(known)} of {len(values)} seeds)"


def run_grid(
    run: Callable[..., dict[str, Any]], grid: list[tuple], settings: dict[str, Any], jobs: int, ray: str | None
) -> list[dict[str, Any]]:
    """``run(*cell, settings)`` for every cell of ``grid``, in order: as Ray tasks on the cluster at ``ray``, in
    ``jobs`` spawned worker processes, or in this process when ``jobs <= 1``."""
    if ray:
        import ray as ray_module

        ray_module.init(address=ray, ignore_reinit_error=True)
        remote = ray_module.remote(run)
        return ray_module.get([remote.remote(*cell, settings) for cell in grid])
    if jobs <= 1:
        return [run(*cell, settings) for cell in grid]
    with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
        return list(pool.map(run, *zip(*grid), [settings] * len(grid)))
