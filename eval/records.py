"""Results files: one JSON line per finished episode, after a header naming the run's config.

Episodes are appended and flushed as they end, so a run that is killed loses only the episodes
in flight; started again with the same config it skips what is there. A file written for
another config is refused, and an unreadable line (a write cut off by a kill) is reported with
its line number and skipped — the episode is simply run again; so is an episode line that
lacks a field the tables need. A header cut off by a kill (nothing else written yet) is
rewritten when what survives of it is a prefix of this config's header. A run owns its file: an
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


# the fields every episode record carries, and their types: a line without them is unreadable
EPISODE_FIELDS: dict[str, tuple[type, ...]] = {
    "policy": (str,),
    "policy_seed": (int,),
    "filtered": (bool,),
    "method": (str,),
    "suite": (str,),
    "suite_key": (str,),
    "index": (int,),
    "success": (bool,),
    "collided": (bool,),
    "collision_steps": (int,),
    "steps": (int,),
    "stuck": (bool,),
}


def _is_episode(item: dict) -> bool:
    """Whether ``item`` has every field of :data:`EPISODE_FIELDS`, of its type (a bool is no int)."""
    for name, types in EPISODE_FIELDS.items():
        value = item.get(name)
        if not isinstance(value, types) or (bool not in types and isinstance(value, bool)):
            return False
    return True


def episode_key(record: dict) -> tuple:
    """What identifies one episode of a run."""
    return (record["policy"], record["policy_seed"], record["filtered"], record["suite_key"], record["index"])


UNKEYED = ("area_files",)  # configuration entries that do not change what a run plays


def config_key(config: dict) -> str:
    """A stable hash of a run configuration (without its ``UNKEYED`` entries)."""
    keyed = {k: v for k, v in config.items() if k not in UNKEYED}
    return hashlib.sha1(json.dumps(keyed, sort_keys=True, default=str).encode()).hexdigest()[:16]


def read_results(path: Path | str) -> tuple[dict | None, list[dict], list[int]]:
    """``(header, records, corrupt line numbers)`` of a results file (records as stored, duplicates too)."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path} is a directory; give the results file (results.jsonl) inside it")
    if not path.exists():
        raise ValueError(f"{path}: no such results file")
    header, records, corrupt = None, [], []
    with open(path, "rb") as f:
        for number, raw in enumerate(f, start=1):
            if not raw.strip():
                continue
            try:
                item = json.loads(raw.decode("utf-8"))
                kind = item["type"]
            except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError):
                corrupt.append(number)
                continue
            if kind == "header" and header is None and isinstance(item.get("config_key"), str):
                header = item
            elif kind == "episode" and _is_episode(item):
                records.append(item)
            else:
                corrupt.append(number)
    return header, records, corrupt


def unique_records(records: list[dict]) -> tuple[list[dict], int]:
    """``(records, number dropped)``: the first record of each episode, in file order."""
    seen: set[tuple] = set()
    out = []
    for r in records:
        key = episode_key(r)
        if key not in seen:
            seen.add(key)
            out.append(r)
    return out, len(records) - len(out)


def _header(config: dict, key: str) -> dict:
    # the config key comes early, so that a header cut off by a kill still says whose it was
    return {
        "type": "header",
        "format": FORMAT,
        "config_key": key,
        "safenav": version(),
        "commit": git_commit(),
        "config": config,
    }


def _cut_header_of(path: Path, key: str) -> bool:
    """Whether ``path`` holds nothing but the start of a header of the config ``key`` (a kill mid-write)."""
    if path.stat().st_size > 1 << 20:  # a header is a few kB
        return False
    text = path.read_bytes().decode("utf-8", errors="replace").strip()
    if "\n" in text:
        return False
    ours = json.dumps({"type": "header", "format": FORMAT, "config_key": key})[:-1]
    return text.startswith(ours) or (bool(text) and ours.startswith(text))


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
        if self.path.is_dir():
            raise ValueError(f"{self.path} is a directory, not a results file")
        if self.path.exists() and self.path.stat().st_size > 0 and _cut_header_of(self.path, self.key):
            warnings.warn(f"{self.path}: rewrote a header cut off by a kill", RuntimeWarning, stacklevel=3)
            self.path.unlink()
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
                    f"{self.path}: skipped unreadable or incomplete line(s) {corrupt}; "
                    "those episodes will be run again",
                    RuntimeWarning,
                    stacklevel=2,
                )
            self.records, duplicates = unique_records(records)
            self.done = {episode_key(r) for r in self.records}
            if duplicates:
                warnings.warn(
                    f"{self.path}: dropped {duplicates} duplicate episode record(s)", RuntimeWarning, stacklevel=3
                )
            self._file = open(self.path, "a")
            self._terminate_partial_line()
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "w")
            self._write(_header(config, self.key))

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
