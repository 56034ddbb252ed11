"""Results files: one JSON line per finished episode, after a header naming the run's config.

Episodes are appended and flushed as they end, so a run that is killed loses only the episodes
in flight; started again with the same config it skips what is there. A file written for
another config is refused, and an unreadable line (a write cut off by a kill) is reported with
its line number and skipped — the episode is simply run again. A run owns its file: an
exclusive lock on ``<file>.lock`` (naming the owner's pid) refuses a second writer, and
duplicate episodes already in a file are dropped on reading, with a warning that counts them.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import warnings
from pathlib import Path

from safenav.tasks.provenance import git_commit, version

FORMAT = 1


class ResultsMismatchError(ValueError):
    """A results file that belongs to another run configuration."""


class ResultsLockedError(ValueError):
    """A results file that another run is writing."""


def _lock(path: Path):
    """An exclusive, non-blocking lock on ``<path>.lock``, which names the owner's pid."""
    lock_path = path.with_name(path.name + ".lock")
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    handle = open(lock_path, "a+")
    try:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.seek(0)
        owner = handle.read().strip() or "unknown"
        handle.close()
        raise ResultsLockedError(
            f"{path} is being written by another run (pid {owner}); wait for it to finish or choose another --out"
        ) from None
    handle.seek(0)
    handle.truncate()
    handle.write(f"{os.getpid()}\n")
    handle.flush()
    return handle


def episode_key(record: dict) -> tuple:
    """What identifies one episode of a run."""
    return (record["policy"], record["policy_seed"], record["filtered"], record["suite_key"], record["index"])


def config_key(config: dict) -> str:
    """A stable hash of a run configuration."""
    return hashlib.sha1(json.dumps(config, sort_keys=True, default=str).encode()).hexdigest()[:16]


def read_results(path: Path | str) -> tuple[dict | None, list[dict], list[int]]:
    """``(header, records, corrupt line numbers)`` of a results file."""
    header, records, corrupt = None, [], []
    with open(path) as f:
        for number, line in enumerate(f, start=1):
            if not line.strip():
                continue
            try:
                item = json.loads(line)
                kind = item["type"]
            except (json.JSONDecodeError, KeyError, TypeError):
                corrupt.append(number)
                continue
            if kind == "header" and header is None:
                header = item
            elif kind == "episode":
                records.append(item)
            else:
                corrupt.append(number)
    return header, records, corrupt


class ResultsStore:
    """Append-only JSONL results of one run configuration."""

    def __init__(self, path: Path | str, config: dict):
        self.path = Path(path)
        self.config = config
        self.key = config_key(config)
        self.records: list[dict] = []
        self.done: set[tuple] = set()
        self._lock = _lock(self.path)  # before looking at the file: two runs may start together
        try:
            self._open()
        except BaseException:
            self._lock.close()
            raise

    def _open(self) -> None:
        config = self.config
        if self.path.exists() and self.path.stat().st_size > 0:
            header, records, corrupt = read_results(self.path)
            if header is None or header.get("config_key") != self.key:
                raise ResultsMismatchError(
                    f"{self.path} holds results of another configuration "
                    f"({'no header' if header is None else header.get('config')}); "
                    "choose another --out, or delete the file to start afresh"
                )
            if corrupt:
                warnings.warn(
                    f"{self.path}: skipped unreadable line(s) {corrupt}; those episodes will be run again",
                    RuntimeWarning,
                    stacklevel=2,
                )
            duplicates = 0
            for r in records:
                if episode_key(r) not in self.done:
                    self.done.add(episode_key(r))
                    self.records.append(r)
                else:
                    duplicates += 1
            if duplicates:
                warnings.warn(
                    f"{self.path}: dropped {duplicates} duplicate episode record(s)", RuntimeWarning, stacklevel=3
                )
            self._file = open(self.path, "a")
            self._terminate_partial_line()
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "w")
            header = {
                "type": "header",
                "format": FORMAT,
                "safenav": version(),
                "commit": git_commit(),
                "config": config,
                "config_key": self.key,
            }
            self._write(header)

    def _terminate_partial_line(self) -> None:
        with open(self.path, "rb") as f:
            f.seek(0, os.SEEK_END)
            if f.tell() and (f.seek(-1, os.SEEK_END) or True) and f.read(1) != b"\n":
                self._file.write("\n")

    def _write(self, item: dict) -> None:
        self._file.write(json.dumps(item) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def add(self, record: dict) -> None:
        """Append one finished episode (ignored if that episode is already stored)."""
        key = episode_key(record)
        if key in self.done:
            return
        record = {"type": "episode", **record}
        self._write(record)
        self.done.add(key)
        self.records.append(record)

    def close(self) -> None:
        """Close the file and release it to other runs."""
        self._file.close()
        self._lock.close()
