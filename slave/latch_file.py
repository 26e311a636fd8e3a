"""The slave process's latch store: the safety latch (slave/latch.py) in a small JSON file that survives the process.

A change is kept only when all of these hold, in order (the writer thread; the 1 kHz loop never waits for
the disk):

    0. the latch's directory and each of its ancestors (those that exist; symbolic links followed) are
       writable by no other user (neither group- nor other-writable), unless sticky (as /tmp is: nobody else
       can then rename or remove a file of ours in it): otherwise another user could remove the latch file or
       put a state of their own in its place. A directory owned by another user than this process's or root
       is said once at load (its owner can remove the file: a root slave writing into a user's volume);
    1. the latch path is no symbolic link and, if it exists, a regular file owned by this process's user;
    2. the temporary file ``<latch>.tmp`` is created new (O_CREAT | O_EXCL | O_NOFOLLOW, mode 0600; a stale
       regular one of ours, left by a crash mid-write, is removed first; a directory, link, FIFO or foreign
       file there is an error), written and fsynced;
    3. it is renamed over the latch file (atomic: a reader sees the old or the new state), and the directory
       is fsynced (the rename itself survives a power cut);
    4. the latch file is read back and parses to exactly the state written.

Only then is the state ``stored``, and the latch reports it to the other stations. Any failure sets
``error`` (the latch then blocks the slave and reports "not persisted") and is printed on stderr at once
(``on_error``, from the writer thread); a later successful write clears it. The same failure again (each
refused arm asks for a write again) is counted in ``failures`` and not printed again until another failure
or a successful write comes between; ``errors`` keeps the first MAX_KEPT_ERRORS of those printed.

``load`` at start never blocks and never trusts the file: an unsafe directory (0. above), a symbolic link
(dangling or not), a FIFO, a directory or device, a file owned by another user, or an unreadable file is
refused with ``error`` set
and a message naming the path (the latch comes up engaged and refuses to arm); no file is a fresh slave,
proved writable by writing its state once, synchronously; a file whose content is not exactly a latch
state (an unknown field, a bad type) raises, and the latch comes up engaged; a stored fault comes up
engaged too (its cause stays in ``fault``: a restart after a latched fault needs a release and an arm).

While the slave runs, the writer thread also watches the file (every ``watch_s``, 1 s by default): a file removed,
or holding another state than the one stored (someone's edit, a restore from a backup), would bring a restarted
slave up in that state (no file: a fresh slave, armed, though it went down e-stopped). The state stored is written
again at once, said (``on_warning``) and counted (``restores``); a write that fails is a failure as above (the
latch then blocks the slave).

One slave to a latch file: ``acquire`` (and ``load``, which calls it) takes an exclusive advisory lock on
``<latch>.lock`` (flock, held while the store is open, released by ``close`` or by the process's end, a kill
too). A second slave on the same file (the same experiment on one host, or one ``--latch-file``) finds it
held and is refused with ``LatchStoreInUse`` naming the holder's pid: two slaves would each write their own
state over the other's, and the file would keep whichever wrote last (one e-stopped, the other armed: a
restart comes up armed). ``teleop slave`` then exits before it opens a session; a store without the lock
never writes, and neither does one whose lock file was removed or replaced meanwhile (a new slave may hold the
new one): that is a store failure, which blocks the slave. A lock path with more than one link (a hard link to
some file of the user's) is refused.

Default location: ``$XDG_STATE_HOME/teleop/<experiment>.slave-latch.json`` (``~/.local/state`` when
unset); ``teleop slave --latch-file PATH`` chooses another (a volume in a container).
"""

from __future__ import annotations

import fcntl
import json
import os
import stat
import sys
import threading
from pathlib import Path
from typing import Callable

from slave.latch import LatchState

FIELDS = ("estop", "armed", "fault", "by")
MAX_FILE_BYTES = 4096
MAX_KEPT_ERRORS = 100  # failures kept for the summary (each one unlike the one before it)
WATCH_S = 1.0  # how often the writer thread checks that the file still holds the state stored


class LatchStoreUnsafe(OSError):
    """The latch path (or its temporary file) is not a regular file this process's user owns."""


class LatchStoreInUse(OSError):
    """Another store (another slave process) holds the latch file's lock."""


def default_latch_path(experiment: str) -> Path:
    base = os.environ.get("XDG_STATE_HOME") or os.path.join(os.path.expanduser("~"), ".local", "state")
    return Path(base) / "teleop" / f"{experiment}.slave-latch.json"


def _print_error(message: str) -> None:
    print(f"teleop slave: LATCH NOT PERSISTED: {message}", file=sys.stderr, flush=True)


def _print_warning(message: str) -> None:
    print(f"teleop slave: latch warning: {message}", file=sys.stderr, flush=True)


def parse_state(text: str, where: Path) -> LatchState:
    """Exactly a latch state, or ValueError naming what is wrong (the latch then comes up engaged)."""
    d = json.loads(text)
    if not isinstance(d, dict):
        raise ValueError(f"{where}: not a latch state (a JSON object with {', '.join(FIELDS)})")
    unknown = sorted(set(d) - set(FIELDS))
    missing = [f for f in FIELDS if f not in d]
    if unknown or missing:
        raise ValueError(f"{where}: not a latch state (unknown fields {unknown}, missing {missing})")
    if not (type(d["estop"]) is bool and type(d["armed"]) is bool and _text_or_none(d["fault"])
            and _text_or_none(d["by"])):
        raise ValueError(f"{where}: not a latch state (estop, armed: booleans; fault, by: strings or null)")
    return LatchState(estop=d["estop"], armed=d["armed"], fault=d["fault"] or None, by=d["by"] or None)


def _text_or_none(v: object) -> bool:
    """A latch file's fault or by: a string, or null for none (files of earlier versions say "" for none: read
    as none)."""
    return v is None or type(v) is str


def encode_state(state: LatchState) -> bytes:
    return (json.dumps({"estop": state.estop, "armed": state.armed, "fault": state.fault, "by": state.by})
            + "\n").encode()


def _check_owned_regular(path: Path, info: os.stat_result, what: str) -> None:
    if stat.S_ISLNK(info.st_mode):
        raise LatchStoreUnsafe(f"{path}: the {what} is a symbolic link: refusing to use it (remove it)")
    if not stat.S_ISREG(info.st_mode):
        raise LatchStoreUnsafe(f"{path}: the {what} is not a regular file: refusing to use it (remove it)")
    if info.st_uid != os.geteuid():
        raise LatchStoreUnsafe(f"{path}: the {what} is owned by uid {info.st_uid}, not by this process's uid "
                               f"{os.geteuid()}: refusing to use it")


def check_directory(path: Path) -> list[str]:
    """Rule 0 of the module docstring for the latch file ``path``: LatchStoreUnsafe naming a directory others
    may write; returns the warnings for directories owned by another user than this process's or root (such
    an owner can remove the latch file, and a slave then comes up as a fresh one: a root slave writing into a
    user's directory, as a container's volume may be)."""
    me = os.geteuid()
    d = path.parent.resolve()
    warnings = []
    for p in (d, *d.parents):
        try:
            info = os.stat(p)
        except FileNotFoundError:
            continue  # made by the first write, as this user's
        writable = info.st_mode & (stat.S_IWGRP | stat.S_IWOTH)
        if writable and not info.st_mode & stat.S_ISVTX:
            who = "its group and others" if writable == stat.S_IWGRP | stat.S_IWOTH else (
                "its group" if writable == stat.S_IWGRP else "others")
            raise LatchStoreUnsafe(f"{path}: its directory {p} is writable by {who} (mode "
                                   f"{stat.S_IMODE(info.st_mode):04o}, not sticky), so another user could replace "
                                   f"or remove the latch file: refusing to keep the latch there (chmod go-w {p})")
        if info.st_uid not in (me, 0):
            warnings.append(f"{path}: its directory {p} is owned by uid {info.st_uid}, who can remove the latch "
                            "file (a slave then comes up as a fresh one, armed)")
    return warnings


def _lstat(path: Path) -> os.stat_result | None:
    try:
        return os.lstat(path)
    except FileNotFoundError:
        return None


def read_state(path: Path) -> LatchState | None:
    """The state in ``path`` (None: no file), never following a link nor blocking on a FIFO."""
    check_directory(path)
    info = _lstat(path)
    if info is None:
        return None
    _check_owned_regular(path, info, "latch file")
    fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    try:
        opened = os.fstat(fd)
        if (opened.st_ino, opened.st_dev) != (info.st_ino, info.st_dev):
            raise LatchStoreUnsafe(f"{path}: the latch file changed while it was opened: refusing to use it")
        data = os.read(fd, MAX_FILE_BYTES + 1)
    finally:
        os.close(fd)
    if len(data) > MAX_FILE_BYTES:
        raise ValueError(f"{path}: more than {MAX_FILE_BYTES} bytes: not a latch state")
    return parse_state(data.decode("utf-8"), path)


class FileLatchStore:
    def __init__(self, path: Path, on_error: Callable[[str], None] = _print_error,
                 on_warning: Callable[[str], None] = _print_warning, watch_s: float = WATCH_S):
        self.path = Path(path)
        self.watch_s = watch_s
        self.restores = 0  # times the file was found removed or changed while running, and written again
        self.on_warning = on_warning
        self.tmp_path = self.path.with_name(self.path.name + ".tmp")
        self.lock_path = self.path.with_name(self.path.name + ".lock")
        self._lock_fd: int | None = None  # the lock file, flocked while this store holds the latch file
        self.on_error = on_error
        self._pending: LatchState | None = None
        self._cv = threading.Condition()
        self._closed = False
        self.writes = 0
        self.failures = 0  # every failed read or write
        # each failure unlike the one before it, in order, the first MAX_KEPT_ERRORS (the slave's summary)
        self.errors: list[str] = []
        self._said: str | None = None  # the failure last said (None once a write succeeds)
        self._error: str | None = None
        self._stored: LatchState | None = None  # what the file holds for certain (None: unknown or failed)
        self._writing = False  # the writer thread is in a write
        self._thread = threading.Thread(target=self._writer, name="latch-writer", daemon=True)
        self._thread.start()

    @property
    def error(self) -> str | None:
        """Why the file cannot be trusted to keep the state (None: its last write or read succeeded)."""
        return self._error

    @property
    def idle(self) -> bool:
        """No state waiting to be written and no write under way."""
        with self._cv:
            return self._pending is None and not self._writing

    def _fail(self, message: str) -> None:
        """A failure is said (on_error: stderr) when it is not the one said last: each refused arm asks for a
        write again, and a flood of them would otherwise say the same failure once a tick."""
        self._stored = None
        self._error = message
        self.failures += 1
        if message == self._said:
            return
        self._said = message
        if len(self.errors) < MAX_KEPT_ERRORS:
            self.errors.append(message)
        self.on_error(message)

    def acquire(self) -> None:
        """Take the latch file's lock (the module docstring): LatchStoreInUse if another store holds it,
        LatchStoreUnsafe if the lock path is not a regular file of this user's with one link. Idempotent."""
        if self._lock_fd is not None:
            return
        path = self.lock_path
        path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        check_directory(self.path)
        for _attempt in range(10):  # (the lock file removed between its open and its lock: open it again)
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0), 0o600)
            try:
                info = os.fstat(fd)
                _check_owned_regular(path, info, "latch's lock file")
                if info.st_nlink != 1:
                    raise LatchStoreUnsafe(f"{path}: the latch's lock file has {info.st_nlink} links: refusing to "
                                           "use it (remove it)")
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "unknown"
                    raise LatchStoreInUse(
                        f"{self.path}: another slave (pid {holder}) holds this latch file: each slave needs its "
                        "own (another --experiment, or --latch-file PATH)") from None
                if not self._same_file(fd):
                    os.close(fd)
                    continue
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            except BaseException:
                os.close(fd)
                raise
            self._lock_fd = fd
            return
        raise LatchStoreInUse(f"{path}: the latch's lock file keeps being replaced: refusing to use it")

    def _same_file(self, fd: int) -> bool:
        """Is the file locked through ``fd`` still the one at the lock path (not removed, nor replaced)?"""
        info = _lstat(self.lock_path)
        opened = os.fstat(fd)
        return info is not None and (info.st_ino, info.st_dev) == (opened.st_ino, opened.st_dev)

    def load(self) -> LatchState | None:
        try:
            for w in check_directory(self.path):
                self.on_warning(w)
            self.acquire()
            state = read_state(self.path)
        except (LatchStoreUnsafe, LatchStoreInUse) as e:
            self._fail(str(e))
            raise
        except OSError as e:
            self._fail(f"{self.path}: cannot read the latch file: {e}")
            raise
        keep = LatchState() if state is None else state  # no file: a fresh slave, armed
        if keep.fault is not None:  # a latched fault comes up engaged: released and re-armed deliberately
            keep = LatchState(estop=True, armed=False, fault=keep.fault, by=keep.by)
        try:  # proved writable now, not at the first e-stop: a store that cannot keep a state never arms
            self._write(keep)
        except (OSError, ValueError) as e:
            self._fail(f"{self.path}: cannot write the latch file: {e}")
        else:
            self._stored = keep
        return None if state is None else keep

    def stored(self) -> LatchState | None:
        """The state last written, fsynced and read back (or read at start); None before any, or after a
        failed write."""
        return self._stored

    def save(self, state: LatchState) -> None:
        with self._cv:
            self._pending = state
            self._cv.notify()

    def _write(self, state: LatchState) -> None:
        fd = self._lock_fd
        if fd is None:
            raise LatchStoreInUse(f"{self.path}: this store does not hold the latch file's lock: not written")
        if not self._same_file(fd):  # someone removed or replaced it: another slave may hold the new one
            raise LatchStoreInUse(f"{self.lock_path}: the latch's lock file was removed or replaced while this "
                                  "slave held it (another slave may hold it now): not written")
        path, tmp = self.path, self.tmp_path
        path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        check_directory(path)  # with what mkdir made (its parents under the umask)
        info = _lstat(path)
        if info is not None:
            _check_owned_regular(path, info, "latch file")
        tinfo = _lstat(tmp)
        if tinfo is not None:  # a stale temporary file of ours (a crash mid-write) goes; anything else is refused
            _check_owned_regular(tmp, tinfo, "latch's temporary file")
            os.unlink(tmp)
        data = encode_state(state)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0), 0o600)
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
        dfd = os.open(path.parent, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
        back = read_state(path)
        if back != state:
            raise LatchStoreUnsafe(f"{path}: read back {back}, not the state written ({state})")
        self.writes += 1

    def _drifted(self) -> LatchState | None:
        """The state stored, if the file no longer holds it (removed, or changed by someone else); else None."""
        stored = self._stored
        if stored is None:  # nothing known to be stored (a failure: the latch blocks meanwhile)
            return None
        try:
            now = read_state(self.path)
        except (OSError, ValueError) as e:
            now, why = None, f"unreadable ({e})"
        else:
            why = "removed" if now is None else f"changed to {now}"
        if now == stored:
            return None
        self.restores += 1
        self.on_warning(f"{self.path}: the latch file was {why} while the slave runs: the state stored ({stored}) "
                        f"is written again")
        return stored

    def _writer(self) -> None:
        while True:
            with self._cv:
                if self._pending is None and not self._closed:
                    self._cv.wait(self.watch_s)
                state, self._pending = self._pending, None
                if state is None and self._closed:
                    return
                if state is not None:
                    self._writing = True
            if state is None:  # no change to write: the file still holds the state stored?
                state = self._drifted()
                if state is None:
                    continue
                with self._cv:
                    if self._pending is not None or self._closed:  # a change came meanwhile: it goes first
                        continue
                    self._writing = True
            try:
                self._write(state)
            except (OSError, ValueError) as e:
                self._fail(f"{self.path}: {e}" if str(self.path) not in str(e) else str(e))
            else:
                self._stored = state
                self._error = None
                self._said = None  # a failure after this one is news again
            finally:
                with self._cv:
                    self._writing = False

    def close(self, timeout_s: float = 5.0, release: bool = True) -> None:
        """Stop the writer (after what it has to write); ``release``: let go of the lock too (else :meth:`unlock`
        later: a slave process keeps it until its session is closed)."""
        with self._cv:
            self._closed = True
            self._cv.notify()
        self._thread.join(timeout_s)
        if release:
            self.unlock()

    def unlock(self) -> None:
        fd, self._lock_fd = self._lock_fd, None
        if fd is not None and not self._thread.is_alive():  # (a writer still in a write keeps it until exit)
            os.close(fd)  # the lock goes with it
