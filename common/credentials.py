"""Per-user zenoh credentials of the authenticated default mode, made at first use.

The store is ``$XDG_CONFIG_HOME/teleop/`` (``~/.config/teleop/`` when XDG_CONFIG_HOME is unset or not
absolute):

    users.txt            the router's user:password dictionary (zenoh transport/auth/usrpwd/dictionary_file)
    <identity>.password  the password of one identity: master, slave, netem, viz, observer, console

Each password is 32 random bytes (``secrets.token_urlsafe``). The directory is created mode 0700 and every
file 0600, written by :func:`common.safe_write.write_private` (a new file opened
``O_CREAT | O_EXCL | O_NOFOLLOW``, fsync-ed, renamed into place). Before anything is read or written the
directory must be a real directory (not a symbolic link), owned by the effective uid, with no group or
other permission bits; each file read must be a regular file (opened ``O_NOFOLLOW``) owned by the effective
uid with mode ``0600`` or narrower. Anything else is refused with :class:`CredentialError` naming the path:
another local user can neither read these secrets nor plant their own. Creation holds an ``flock`` on
``.lock`` in the directory, so processes started at once (the demo's router, relay, slave, master) agree
on one set of passwords.
"""

from __future__ import annotations

import fcntl
import os
import secrets
import stat
from dataclasses import dataclass
from pathlib import Path

IDENTITIES = ("master", "slave", "netem", "viz", "observer", "console")
DICTIONARY = "users.txt"


class CredentialError(ValueError):
    """The credential store is unusable (named path, reason)."""


def store_dir(env: dict | None = None) -> Path:
    """``$XDG_CONFIG_HOME/teleop`` if XDG_CONFIG_HOME is an absolute path, else ``~/.config/teleop``."""
    env = os.environ if env is None else env
    base = env.get("XDG_CONFIG_HOME", "")
    if not base or not os.path.isabs(base):
        base = os.path.join(os.path.expanduser("~"), ".config")
    return Path(base) / "teleop"


def check_dir(d: Path) -> None:
    """CredentialError unless ``d`` is a directory (not a link) owned by this uid, without group/other bits."""
    try:
        info = os.lstat(d)
    except FileNotFoundError:
        raise CredentialError(f"{d}: no such credential directory") from None
    if stat.S_ISLNK(info.st_mode):
        raise CredentialError(f"{d} is a symbolic link: refusing to keep credentials through it (remove it)")
    if not stat.S_ISDIR(info.st_mode):
        raise CredentialError(f"{d} exists and is not a directory")
    if info.st_uid != os.geteuid():
        raise CredentialError(f"{d} is owned by uid {info.st_uid}, not by this user (uid {os.geteuid()}): "
                              f"refusing to use credentials someone else controls")
    if info.st_mode & 0o077:
        raise CredentialError(f"{d} has mode {stat.S_IMODE(info.st_mode):04o}: group or others may enter it "
                              f"(chmod 700 {d}, or remove it to have it made again)")


def read_secret(path: Path) -> str:
    """The text of a credential file: a regular file (not followed if a link) owned by this uid, mode 0600."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NONBLOCK", 0))
    except FileNotFoundError:
        raise CredentialError(f"{path}: no such credential file") from None
    except OSError as e:  # ELOOP: a symbolic link
        raise CredentialError(f"{path}: cannot be opened as a credential file ({e.strerror})") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise CredentialError(f"{path} is not a regular file")
        if info.st_uid != os.geteuid():
            raise CredentialError(f"{path} is owned by uid {info.st_uid}, not by this user (uid {os.geteuid()})")
        if info.st_mode & 0o077:
            raise CredentialError(f"{path} has mode {stat.S_IMODE(info.st_mode):04o}: readable beyond its owner "
                                  f"(chmod 600 {path})")
        if info.st_size > 64 * 1024:
            raise CredentialError(f"{path} is {info.st_size} bytes: not a credential file (at most 64 kB)")
        return os.read(fd, 64 * 1024 + 1).decode()
    finally:
        os.close(fd)


def _parse_dictionary(text: str) -> dict[str, str]:
    out = {}
    for ln in text.splitlines():
        name, sep, pw = ln.strip().partition(":")
        if sep and name and pw:
            out[name] = pw
    return out


@dataclass(frozen=True)
class Store:
    """A checked credential directory (see the module docstring)."""
    directory: Path

    @property
    def dictionary(self) -> Path:
        return self.directory / DICTIONARY

    def password(self, identity: str) -> str:
        if identity not in IDENTITIES:
            raise CredentialError(f"no credentials for identity {identity!r} in {self.directory} "
                                  f"(known: {', '.join(IDENTITIES)})")
        pw = read_secret(self.directory / f"{identity}.password").strip()
        if not pw:
            raise CredentialError(f"{self.directory / f'{identity}.password'} is empty")
        return pw

    def check_dictionary(self) -> Path:
        """The dictionary's path once it is checked (the router's zenoh session reads it by path)."""
        if not _parse_dictionary(read_secret(self.dictionary)):
            raise CredentialError(f"{self.dictionary}: no user:password line")
        return self.dictionary


def ensure(directory: Path | None = None) -> Store:
    """The store, created at first use (directory 0700, files 0600), checked every time."""
    from common.safe_write import write_private

    d = Path(directory) if directory is not None else store_dir()
    d.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.mkdir(d, 0o700)
    except FileExistsError:
        pass
    check_dir(d)
    lock = os.open(d / ".lock", os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0), 0o600)
    try:
        fcntl.flock(lock, fcntl.LOCK_EX)
        dic = d / DICTIONARY
        known = _parse_dictionary(read_secret(dic)) if os.path.lexists(dic) else {}
        missing = [n for n in IDENTITIES if n not in known]
        for n in missing:
            known[n] = secrets.token_urlsafe(32)
        if missing:
            write_private(dic, "".join(f"{n}:{pw}\n" for n, pw in known.items()))
        for n in IDENTITIES:
            f = d / f"{n}.password"
            if n in missing or not os.path.lexists(f):
                write_private(f, known[n] + "\n")
    finally:
        os.close(lock)
    return Store(d)
