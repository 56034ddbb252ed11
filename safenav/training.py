"""Several trainings as parallel jobs (local processes or Ray tasks), with a progress bar.

Each job is :func:`agents.train.train_job`: it trains one config in its own run folder and
resumes from that folder's checkpoints, so a stopped ``safenav train`` is rerun to go on. The
bar sums the steps every run has written to its ``status.json``; with Ray on a cluster, the
output folder must be on storage that the nodes share (the policy files are written there too).
"""

from __future__ import annotations

from collections.abc import Callable
from multiprocessing import get_context
from pathlib import Path

from safenav.agents.callbacks import read_status
from safenav.agents.train import TrainConfig, run_folder, train_job
from safenav.eval.jobs import WorkerLost, completed
from safenav.eval.progress import Progress


class TrainingProgress(Progress):
    """Steps done over all runs (read from their status files), runs finished, throughput and ETA."""

    def __init__(self, configs: list[TrainConfig], out: Path | str, enabled: bool = True, stream=None):
        self.folders = [run_folder(out, cfg) for cfg in configs]
        self.finished = 0
        super().__init__(sum(cfg.steps for cfg in configs), "steps", self.steps(), enabled, stream)

    def steps(self) -> int:
        """Environment steps done so far, over all runs (each capped at its own target)."""
        done = 0
        for folder in self.folders:
            status = read_status(folder)
            if status:
                done += min(int(status["timesteps"]), int(status["total"]))
        return done

    def refresh(self, force: bool = False) -> None:
        """Re-read the runs' status files and redraw."""
        self.done = self.steps()
        details = f"{self.finished}/{len(self.folders)} runs done, {self.rate():,.0f} steps/s"
        self.update(self.done, details, force=force)

    def job_done(self, message: str) -> None:
        """Count a finished run and print ``message`` above the bar."""
        self.finished += 1
        self.say(message)
        self.refresh(force=self.finished == len(self.folders))


def train_many(
    configs: list[TrainConfig],
    out: Path | str,
    workers: int = 1,
    executor: str = "local",
    ray_address: str | None = None,
    progress: bool = True,
    report: Callable[[str], None] | None = None,
    on_finished: Callable[[int, Path], None] | None = None,
) -> list[Path]:
    """Train every config (one process or Ray task each, one torch thread); policy paths in order.

    ``on_finished(index, policy_path)`` runs as each job ends (to export or commit it at once).

    Local jobs run in spawned worker processes even for one run, so the bar can follow it.
    Finished runs are not retrained; interrupted ones resume from their last checkpoint.
    """
    status = TrainingProgress(configs, out, enabled=progress)
    results: dict[int, Path] = {}
    jobs = [(cfg, str(out)) for cfg in configs]
    try:
        for index, path in completed(
            train_job,
            jobs,
            executor=executor,
            workers=workers,
            context=get_context("spawn"),
            ray_address=ray_address,
            tick=status.refresh,
        ):
            results[index] = Path(path)
            cfg = configs[index]
            message = f"[{len(results)}/{len(configs)}] {cfg.algo} seed {cfg.seed}: {path}"
            status.job_done(message)
            if report is not None:
                report(message)
            if on_finished is not None:
                on_finished(index, Path(path))
    except WorkerLost as err:
        raise RuntimeError(
            f"{err}; finished runs are kept and the others resume from their last checkpoint "
            f"when the same command is run again (runs folder {out})"
        ) from None
    finally:
        status.close()
    return [results[i] for i in range(len(configs))]
