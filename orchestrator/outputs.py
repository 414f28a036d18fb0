"""What a command leaves behind, and how it tells the user what it is doing: output
folders that are replaced whole or not at all, Ctrl-C as a request, progress on stderr,
and the memory a run's record needs, checked before it starts.

An output folder (``run``, ``sweep``) is written into a fresh temporary folder beside
``--out`` and renamed into place at the end (the previous ``--out`` moved aside first
and removed only after the rename), so no file of an earlier run survives beside new
ones and an interrupted or failing command leaves the old folder as it was.  While a
command writes, it holds an exclusive lock (``.NAME.lock`` beside ``--out``, an
``flock`` that dies with the process): a second command with the same ``--out`` is
refused with one line before it runs anything.  A folder is replaced only when it is
empty or holds nothing but the files these commands write.
"""
from __future__ import annotations

import errno
import fcntl
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import Callable, Optional

__all__ = ["OutputFolder", "check_out_file", "replace_file", "Interrupt", "Interrupted",
           "Ticker", "new_run_id", "check_memory", "OUTPUT_NAMES"]

#: what run and sweep write: a folder holding only these may be replaced
OUTPUT_NAMES = ("results.csv", "results_units.json", "summary.json", "arm.gif",
                "sweep.csv", "sweep.units.json", "sweep.png", "fig_*.png")


class Interrupted(Exception):
    """Ctrl-C (SIGINT) stopped the command; ``str()`` is the one line for the user."""


def new_run_id() -> str:
    """A name for one command's outputs: UTC time, process id and a random part
    ('20261217T153834Z-4711-3f9a1c'); in summary.json and every figure's metadata."""
    return f"{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}-{os.getpid()}-" \
           f"{uuid.uuid4().hex[:6]}"


def _ours(name: str) -> bool:
    from fnmatch import fnmatch
    return any(fnmatch(name, pat) for pat in OUTPUT_NAMES)


def _writable_parent(out: Path, shown: str, make: bool = False) -> Path:
    """The folder that will hold ``out``: ValueError (one line) when it cannot be made
    or written.  Nothing is made unless ``make`` (then the missing folders are)."""
    parent = out.parent
    base = parent
    while not base.exists() and base != base.parent:
        base = base.parent
    if not base.is_dir():
        raise ValueError(f"--out {shown}: cannot be made ({base} is a file)")
    try:                                   # a real write: os.access is True for root
        fd, probe = tempfile.mkstemp(prefix=".flexarm-probe-", dir=base)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ValueError(f"--out {shown}: cannot be written ({exc.strerror} in "
                         f"{base})") from None
    if make:
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ValueError(f"--out {shown}: cannot be made ({exc.strerror})") from None
    return parent


class OutputFolder:
    """``--out`` of a command that writes a folder: checked and locked on entry, written
    in :attr:`path` (a temporary folder beside it), put in place by :meth:`commit`.
    Leaving the ``with`` block without a commit removes the temporary folder and keeps
    the old ``--out`` as it was.

    Raises ValueError with one line, before anything runs, when ``--out`` is a file, is a
    folder holding files these commands do not write, cannot be made or written, or is
    being written by another command."""

    def __init__(self, out, shown: Optional[str] = None):
        self.shown = str(out) if shown is None else shown
        self.out = Path(os.path.abspath(os.path.expanduser(str(out))))
        self.path: Optional[Path] = None
        self._lock_fd: Optional[int] = None
        self._lock_path = self.out.with_name(f".{self.out.name}.lock")

    def check(self) -> None:
        """The checks of the ``with`` statement, without making or locking anything."""
        out, shown = self.out, self.shown
        if out.is_symlink() or (out.exists() and not out.is_dir()):
            raise ValueError(f"--out {shown}: is a file, not a folder")
        _writable_parent(out, shown)
        if out.is_dir():
            if not os.access(out, os.W_OK | os.X_OK):
                raise ValueError(f"--out {shown}: cannot be written")
            foreign = sorted(e.name for e in os.scandir(out) if not _ours(e.name))
            if foreign:
                raise ValueError(f"--out {shown}: holds {foreign[0]!r}, not an output of "
                                 "flexarm; the folder is replaced whole, so give a new or "
                                 "empty folder")

    def _lock(self) -> None:
        """An exclusive flock on .NAME.lock beside --out (retried when the file was
        removed by its last holder between our open and our lock)."""
        for _ in range(20):
            try:
                fd = os.open(self._lock_path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise ValueError(f"--out {self.shown}: cannot be locked "
                                 f"({exc.strerror})") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno not in (errno.EAGAIN, errno.EACCES):
                    raise ValueError(f"--out {self.shown}: cannot be locked "
                                     f"({exc.strerror})") from None
                try:
                    who = self._lock_path.read_text().strip() or "another command"
                except OSError:
                    who = "another command"
                raise ValueError(f"--out {self.shown}: {who} is writing there; wait for "
                                 "it or give another --out") from None
            try:
                same = os.stat(self._lock_path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.write(fd, f"flexarm (process {os.getpid()})\n".encode())
                self._lock_fd = fd
                return
            os.close(fd)
        raise ValueError(f"--out {self.shown}: cannot be locked")

    def _unlock(self) -> None:
        if self._lock_fd is not None:
            try:
                os.unlink(self._lock_path)
            except OSError:
                pass
            os.close(self._lock_fd)
            self._lock_fd = None

    def __enter__(self) -> "OutputFolder":
        self.check()
        _writable_parent(self.out, self.shown, make=True)
        self._lock()
        try:
            self.check()                      # again, now that no one else writes
            self.path = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.tmp-",
                                              dir=self.out.parent))
            os.chmod(self.path, 0o777 & ~_umask())       # as mkdir would make it
        except BaseException:
            self._unlock()
            raise
        return self

    def commit(self) -> Path:
        """Put the temporary folder in place of ``--out``; returns ``--out``."""
        old = None
        if self.out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.old-", dir=self.out.parent))
            os.rename(self.out, old / "out")
        os.rename(self.path, self.out)
        self.path = None
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return self.out

    def __exit__(self, *exc) -> None:
        try:
            if self.path is not None:
                shutil.rmtree(self.path, ignore_errors=True)
                self.path = None
        finally:
            self._unlock()


def check_out_file(out, shown: Optional[str] = None) -> Path:
    """``--out FILE`` (export-ssp) checked before anything runs: not a folder, its folder
    made and writable; ValueError with one line otherwise."""
    shown = str(out) if shown is None else shown
    path = Path(os.path.abspath(os.path.expanduser(str(out))))
    if path.is_dir():
        raise ValueError(f"--out {shown}: is a folder, not a file")
    _writable_parent(path, shown)              # made when the file is written
    if path.exists() and not os.access(path, os.W_OK):
        raise ValueError(f"--out {shown}: cannot be written")
    return path


def replace_file(path: Path, write: Callable[[Path], None]) -> Path:
    """``write(tmp)`` into a temporary file beside ``path``, then rename it over
    ``path``: the file is whole or absent, never half written."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


class Interrupt:
    """SIGINT (Ctrl-C) as a request, for the ``with`` block (main thread only).

    Inside :meth:`soft` sections (the run loop, which looks at :attr:`pressed` at every
    sample and stops there) the first Ctrl-C only sets :attr:`pressed`; elsewhere, and
    at the second Ctrl-C, it raises KeyboardInterrupt where the program is, also inside
    an FMU's Python slave (whose call then fails: :attr:`pressed` tells the caller that
    the failure is the interrupt)."""

    def __init__(self):
        self.pressed = False
        self._soft = 0
        self._old = None

    def _handler(self, signum, frame):
        first = not self.pressed
        self.pressed = True
        if self._soft and first:
            return
        raise KeyboardInterrupt

    def __enter__(self) -> "Interrupt":
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc) -> None:
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
            self._old = None

    class _Soft:
        def __init__(self, owner):
            self.owner = owner

        def __enter__(self):
            self.owner._soft += 1

        def __exit__(self, *exc):
            self.owner._soft -= 1

    def soft(self) -> "_Soft":
        return Interrupt._Soft(self)


class Ticker:
    """Progress on stderr while a ``with`` block runs: ``status()`` (a callable giving
    one short line, e.g. 't = 3.2 of 10 s') with the elapsed time, first after
    ``first`` seconds, then every ``every`` seconds: a plain line each time when stderr
    is not a terminal, one line rewritten in place when it is (then every 0.5 s).  A
    thread that sleeps in between; it prints nothing for a block shorter than
    ``first``."""

    def __init__(self, label: str, status: Optional[Callable[[], str]] = None,
                 first: float = 2.0, every: float = 3.0, stream=None):
        self.label, self.status = label, status or (lambda: "")
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.first, self.every = first, (0.5 if self.tty else every)
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None
        self._t0 = 0.0
        self.lines = 0

    def line(self) -> str:
        s = self.status()
        return f"{self.label}: {s + ', ' if s else ''}{time.monotonic() - self._t0:.0f} s " \
               "elapsed"

    def _loop(self) -> None:
        wait = self.first
        while not self._stop.wait(wait):
            text = self.line()
            if self.tty:
                self.stream.write(f"\r{text}\x1b[K")
            else:
                self.stream.write(text + "\n")
            self.stream.flush()
            self.lines += 1
            wait = self.every

    def __enter__(self) -> "Ticker":
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._loop, name="flexarm-progress",
                                        daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        if self.tty and self.lines:
            self.stream.write("\n")
            self.stream.flush()


def available_memory() -> Optional[int]:
    """Bytes of memory available to a new allocation (Linux MemAvailable; else the free
    physical pages); None when unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for ln in fh:
                if ln.startswith("MemAvailable:"):
                    return int(ln.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _size(n: float) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} PiB"


def check_memory(t_end: float, interval: float, columns: int, copies: int = 2,
                 what: str = "--t-end", available: Optional[int] = None) -> int:
    """Bytes a run's record needs: (t_end / interval + 1) rows x ``columns`` x 8 bytes,
    ``copies`` times (the recorder and the table written from it).  ValueError with one
    line naming the size when that exceeds the available memory."""
    rows = int(t_end / interval) + 1
    need = rows * columns * 8 * copies
    avail = available_memory() if available is None else available
    if avail is not None and need > avail:
        raise ValueError(f"{what} {t_end:g}: the record of a run is {rows:.3g} rows x "
                         f"{columns} columns x 8 bytes = {_size(rows * columns * 8)}, "
                         f"{_size(need)} with its copies ({copies} at once), more than the "
                         f"{_size(avail)} available; shorten --t-end or raise "
                         "--output-interval")
    return need
