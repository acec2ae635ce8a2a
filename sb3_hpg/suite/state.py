"""
The suite's state on disk: files written atomically, the one-writer locks, and the identity of a run folder.

- :func:`atomic_write_text`: a state file is written aside (``NAME.tmp.<pid>``), flushed to disk and renamed
  over ``NAME``: a reader (or a process killed half-way) sees the old file or the new one, never a part;
- :class:`FolderLock`: an exclusive ``flock`` on a lock file, held while a process writes (the suite's driver on
  ``-f/.sb3_hpg_suite/driver.lock``, a run's training on ``RUN_DIR/suite_run.lock``). The kernel releases it
  when the process dies, SIGKILL included, so a lock is never stale; the file says who holds it. On a cluster
  the folder must be on a file system whose locks are seen by every node (NFS with its lock service or v4,
  Lustre / GPFS / BeeGFS with locking on; not a ``nolock`` / ``local_lock`` mount);
- :func:`run_identity` / :func:`check_identity`: what a run folder was started for (algorithm, label, env,
  seed, the yaml entry and the ``sb3-hpg train`` flags that change the result), kept in ``RUN_DIR/suite_run.json``.
  The suite trains a run only into a folder of the same identity, or a new one.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import socket
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

IDENTITY_FILE = "suite_run.json"
RUN_LOCK_FILE = "suite_run.lock"
#: ``sb3-hpg train`` flags that do not change what a run learns (left out of its identity), with their values
NEUTRAL_FLAGS_WITH_VALUE = (
    "-n",
    "--n-timesteps",
    "--device",
    "-tb",
    "--tensorboard-log",
    "--verbose",
    "--log-interval",
)
NEUTRAL_SWITCHES = ("-P", "--progress")


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (a temporary file in the same folder, flushed, then renamed)."""
    path = Path(path)
    tmp = path.with_name(f"{path.name}.tmp.{os.getpid()}")
    with open(tmp, "w") as file:
        file.write(text)
        file.flush()
        os.fsync(file.fileno())
    os.replace(tmp, path)


def atomic_replace(tmp: Path, path: Path) -> None:
    """Rename a finished file ``tmp`` over ``path`` after flushing it to disk."""
    with open(tmp, "rb") as file:
        os.fsync(file.fileno())
    os.replace(tmp, path)


class LockedError(RuntimeError):
    """The lock is held by another process; ``holder`` is what that process wrote in the lock file."""

    def __init__(self, path: Path, holder: dict[str, Any]) -> None:
        self.path = path
        self.holder = holder
        super().__init__(f"{path} is held by {describe_holder(holder)}")


def describe_holder(holder: dict[str, Any]) -> str:
    """``pid P on host H since T (COMMAND)`` of a lock file's content."""
    if not holder:
        return "another process (no details in the lock file)"
    since = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(float(holder.get("since", 0))))
    what = f" ({holder['what']})" if holder.get("what") else ""
    return f"pid {holder.get('pid')} on host {holder.get('host')} since {since}{what}"


class FolderLock:
    """
    An exclusive lock on ``path`` (``flock``), taken by :meth:`acquire` and released by :meth:`release` or when the
    process ends. While held, the file holds ``{"pid", "host", "since", "what"}`` of the holder.

    :param path: the lock file (created if missing)
    :param what: a short description of the holder, for the messages of the processes it keeps out
    """

    def __init__(self, path: Path, what: str = "") -> None:
        self.path = Path(path)
        self.what = what
        self._fd: int | None = None

    def holder(self) -> dict[str, Any]:
        """What the lock file says of its holder (``{}`` if nothing readable)."""
        try:
            return json.loads(self.path.read_text() or "{}")
        except (OSError, ValueError):
            return {}

    def acquire(self, wait: float = 0.0, on_wait: Any = None) -> FolderLock:
        """
        Take the lock, waiting up to ``wait`` seconds for its holder to release it (``on_wait(holder)`` is called
        once when waiting starts).

        :raises LockedError: still held by another process after ``wait`` seconds
        """
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        deadline = time.monotonic() + wait
        told = False
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    os.close(fd)
                    raise LockedError(self.path, self.holder()) from None
                if on_wait is not None and not told:
                    on_wait(self.holder())
                    told = True
                time.sleep(0.5)
        info = {"pid": os.getpid(), "host": socket.gethostname(), "since": time.time(), "what": self.what}
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(info).encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.ftruncate(self._fd, 0)
                fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> FolderLock:
        return self if self._fd is not None else self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


# ---------------------------------------------------------------------------- identity of a run folder


def identity_args(train_args: Sequence[str]) -> list[str]:
    """The ``sb3-hpg train`` flags of a run that belong to its identity (:data:`NEUTRAL_FLAGS_WITH_VALUE` out)."""
    kept: list[str] = []
    args = list(train_args)
    i = 0
    while i < len(args):
        flag = args[i].split("=", 1)[0]
        if flag in NEUTRAL_FLAGS_WITH_VALUE:
            i += 1 if "=" in args[i] else 2
            continue
        if flag in NEUTRAL_SWITCHES:
            i += 1
            continue
        kept.append(args[i])
        i += 1
    return kept


def run_identity(
    algo: str, label: str, env_id: str, seed: int, train_args: Sequence[str], config: dict[str, Any] | None
) -> dict[str, Any]:
    """
    The identity of a run: what it was started for.

    :param config: the yaml entry its hyper-parameters come from (``{"file": path, "entry": {...}}``)
    """
    return {
        "algo": algo,
        "label": label or algo,
        "env_id": env_id,
        "seed": int(seed),
        "train_args": identity_args(train_args),
        "config": json.loads(json.dumps(config, sort_keys=True, default=str)) if config is not None else None,
    }


def read_identity(run_dir: Path) -> dict[str, Any] | None:
    """The identity recorded in a run folder, or ``None`` (no file, or not readable)."""
    try:
        return json.loads((Path(run_dir) / IDENTITY_FILE).read_text())
    except (OSError, ValueError):
        return None


#: rl-zoo3's flags whose ``KEY:VALUE`` items form a mapping (``StoreDict``): their order does not matter
MAPPING_FLAGS = ("-params", "--hyperparams", "--env-kwargs", "--eval-env-kwargs")


def canonical_args(train_args: Sequence[str]) -> list[str]:
    """
    Train flags in a form where equal settings compare equal: the ``KEY:VALUE`` items after a flag of
    :data:`MAPPING_FLAGS` sorted by key (the last of a repeated key kept, as rl-zoo3 reads them), every other
    flag in its place.
    """
    args = list(train_args)
    canonical: list[str] = []
    i = 0
    while i < len(args):
        canonical.append(args[i])
        i += 1
        if canonical[-1] in MAPPING_FLAGS:
            items: dict[str, str] = {}
            while i < len(args) and not args[i].startswith("-") and ":" in args[i]:
                items[args[i].split(":", 1)[0]] = args[i]
                i += 1
            canonical.extend(items[key] for key in sorted(items))
    return canonical


def identity_difference(recorded: dict[str, Any], wanted: dict[str, Any]) -> str | None:
    """
    The first difference between two identities as a short phrase, or ``None`` if they are the same (train flags
    compared by :func:`canonical_args`: the same hyper-parameters in another order are the same run).
    """
    for key in ("algo", "label", "env_id", "seed", "train_args", "config"):
        if key == "config" and (recorded.get(key) or {}).get("entry") == (wanted.get(key) or {}).get("entry"):
            continue  # the same entry read from another path (a moved clone, SB3_HPG_HYPERPARAMS): the same run
        if key == "train_args" and canonical_args(recorded.get(key) or []) == canonical_args(wanted.get(key) or []):
            continue
        if recorded.get(key) != wanted.get(key):
            if key == "train_args":
                return f"train flags {' '.join(recorded.get(key) or []) or '(none)'!r}, now {' '.join(wanted[key]) or '(none)'!r}"
            if key == "config":
                old, new = recorded.get(key) or {}, wanted.get(key) or {}
                old_entry, new_entry = old.get("entry") or {}, new.get("entry") or {}
                keys = sorted(k for k in set(old_entry) | set(new_entry) if old_entry.get(k) != new_entry.get(k))
                changes = ", ".join(f"{k}: {old_entry.get(k)!r} -> {new_entry.get(k)!r}" for k in keys[:4])
                return f"yaml entry changed ({changes or 'reordered'})"
            return f"{key} {recorded.get(key)!r}, now {wanted.get(key)!r}"
    return None


#: Files that only the suite writes (a folder of an earlier suite version has them, but no identity file)
SUITE_CONTENT = ("suite_done.json", "suite_checkpoint", "suite_attempt1.log", "suite_run.pid")


def folder_state(run_dir: Path, env_id: str) -> str:
    """
    What a run folder holds: ``"new"`` (missing or empty), ``"suite"`` (an identity file), ``"suite-legacy"``
    (the suite's files without an identity file: an earlier version), or ``"foreign"`` (a run of another
    command, e.g. ``sb3-hpg train``, or files the suite does not know).
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir() or not any(run_dir.iterdir()):
        return "new"
    if (run_dir / IDENTITY_FILE).is_file():
        return "suite"
    if any((run_dir / name).exists() for name in SUITE_CONTENT) or list(run_dir.glob("suite_attempt*.log")):
        return "suite-legacy"
    return "foreign"
